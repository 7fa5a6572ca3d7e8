"""SB3 PPO throughput with and without the filter, 1 torch thread, interleaved rounds, two ways to vectorise.

One PPO learner (MlpPolicy, 2048 steps per update) per configuration (bare, through the one-step filter
``horizon=0`` and through the default filter, the horizon layer) is built and warmed up once; each round every
learner learns ``--steps`` more steps, in an order rotated round by round, so that a load burst of a few seconds
hits every configuration alike. Reported: the median steps/s of each over the rounds, and the median over rounds of
each round's ratio to bare. On a shared 2-core machine one configuration's rounds spread by ±20 %, more than the
filter costs, so the time PPO waits in ``VecEnv.step`` is timed as well: the learner's own time (the total less the
env's) being the same in every configuration, the filter's cost is ``(env_mode − env_bare) / total_bare``, each a
median over rounds [µs per vector step]. ``--vec``:

* ``dummy``: SB3's ``make_vec_env(n_envs)`` of single envs (``cbf_gym/UnicycleNav-v0``, ``cbf_gym/SafeUnicycleNav-v0``:
  one ``SafetyFilter`` per env);
* ``native``: :class:`cbf_gym.sb3.VecEnvAdapter` of the native vector env (``gym.make_vec(...,
  vectorization_mode="vector_entry_point")``), bare or under one ``VectorSafetyFilter`` for all N worlds, with SB3's
  ``VecMonitor``;
* ``both`` (default): the two, interleaved.

Usage::

    python benchmarks/bench_ppo.py [--n-envs 8] [--steps 2048] [--rounds 24] [--level 1] [--vec both]

Reported, never asserted.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import cbf_gym  # (also registers the ids)


class _TimedStep:
    """Wraps a VecEnv's ``step_wait`` (PPO's ``env.step`` is ``step_async`` then ``step_wait``) to sum its time [s]."""

    def __init__(self, venv: object) -> None:
        self.seconds = 0.0
        inner = venv.step_wait  # type: ignore[attr-defined]

        def step_wait() -> object:
            t = time.perf_counter()
            out = inner()
            self.seconds += time.perf_counter() - t
            return out

        venv.step_wait = step_wait  # type: ignore[attr-defined]


def _env_id(mode: str) -> str | gym.envs.registration.EnvSpec:
    if mode == "bare":
        return "cbf_gym/UnicycleNav-v0"
    spec = gym.spec("cbf_gym/SafeUnicycleNav-v0")
    if mode == "one-step":
        wrapper = dataclasses.replace(spec.additional_wrappers[0], kwargs={"horizon": 0.0})
        spec = dataclasses.replace(spec, additional_wrappers=(wrapper,))
    return spec


def _venv(vec: str, mode: str, n_envs: int, level: int, seed: int) -> object:
    if vec == "dummy":
        env_id = _env_id(mode)
        return make_vec_env(lambda env_id=env_id: gym.make(env_id, level=level), n_envs=n_envs, seed=seed)
    from stable_baselines3.common.vec_env import VecMonitor

    from cbf_gym.sb3 import VecEnvAdapter

    envs = gym.make_vec("cbf_gym/UnicycleNav-v0", n_envs, vectorization_mode="vector_entry_point", level=level)
    if mode != "bare":
        envs = cbf_gym.VectorSafetyFilter(envs, **({"horizon": 0.0} if mode == "one-step" else {}))
    venv = VecMonitor(VecEnvAdapter(envs))
    venv.seed(seed)
    return venv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=2048, help="steps per round (2048: one PPO rollout and update)")
    parser.add_argument("--rounds", type=int, default=24)
    parser.add_argument("--level", type=int, default=1)
    parser.add_argument("--vec", choices=("dummy", "native", "both"), default="both")
    args = parser.parse_args()
    torch.set_num_threads(1)
    vecs = ("dummy", "native") if args.vec == "both" else (args.vec,)
    modes = ("bare", "one-step", "default")
    keys = [(v, m) for v in vecs for m in modes]
    rates: dict[tuple[str, str], list[float]] = {k: [] for k in keys}
    env_us: dict[tuple[str, str], list[float]] = {k: [] for k in keys}
    total_us: dict[tuple[str, str], list[float]] = {k: [] for k in keys}
    models, timers = {}, {}
    for vec, mode in keys:  # one learner per configuration, kept for every round
        venv = _venv(vec, mode, args.n_envs, args.level, 0)
        models[vec, mode] = PPO("MlpPolicy", venv, n_steps=2048 // args.n_envs, batch_size=256, seed=0, device="cpu")
        models[vec, mode].learn(2048)  # warm-up (compiles, allocates)
        timers[vec, mode] = _TimedStep(venv)
    per_step = 1e6 * args.n_envs / args.steps  # [µs per vector step] of one second of a round
    for r in range(args.rounds):
        for vec, mode in keys[r % len(keys):] + keys[: r % len(keys)]:  # rotated: no configuration always first
            timer = timers[vec, mode]
            timer.seconds = 0.0
            t = time.perf_counter()
            models[vec, mode].learn(args.steps, reset_num_timesteps=False)
            seconds = time.perf_counter() - t
            rates[vec, mode].append(args.steps / seconds)
            env_us[vec, mode].append(timer.seconds * per_step)
            total_us[vec, mode].append(seconds * per_step)
    for model in models.values():
        model.get_env().close()
    print(f"PPO n_envs={args.n_envs}, level {args.level}, {args.steps} steps x {args.rounds} rounds, medians:")
    for vec in vecs:
        bare = float(np.median(rates[vec, "bare"]))
        env_bare, total_bare = float(np.median(env_us[vec, "bare"])), float(np.median(total_us[vec, "bare"]))
        for mode in modes:
            vals = rates[vec, mode]
            med = float(np.median(vals))
            paired = float(np.median(np.divide(vals, rates[vec, "bare"])))
            env = float(np.median(env_us[vec, mode]))
            print(f"  {vec:>6} {mode:>9}: {med:5.0f} steps/s ({med / bare - 1:+.1%} vs bare; per round "
                  f"{paired - 1:+.1%}, rounds {min(vals):.0f}-{max(vals):.0f}); env {env:4.0f} of "
                  f"{float(np.median(total_us[vec, mode])):4.0f} us per vector step, the filter "
                  f"{(env - env_bare) / total_bare:+.1%} of bare PPO's time")


if __name__ == "__main__":
    main()
