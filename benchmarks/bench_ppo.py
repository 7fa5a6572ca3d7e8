"""SB3 PPO throughput with and without the filter, 1 torch thread, interleaved rounds, two ways to vectorise.

For each round, PPO (MlpPolicy) learns ``--steps`` steps bare, through the one-step filter (``horizon=0``) and
through the default filter (horizon layer); the report is the median steps/s of each over the rounds. ``--vec``:

* ``dummy``: SB3's ``make_vec_env(n_envs)`` of single envs (``cbf_gym/UnicycleNav-v0``, ``cbf_gym/SafeUnicycleNav-v0``:
  one ``SafetyFilter`` per env);
* ``native``: :class:`cbf_gym.sb3.VecEnvAdapter` of the native vector env (``gym.make_vec(...,
  vectorization_mode="vector_entry_point")``), bare or under one ``VectorSafetyFilter`` for all N worlds, with SB3's
  ``VecMonitor``;
* ``both`` (default): the two, interleaved.

Usage::

    python benchmarks/bench_ppo.py [--n-envs 8] [--steps 16384] [--rounds 3] [--level 1] [--vec both]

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
    parser.add_argument("--steps", type=int, default=16384)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--level", type=int, default=1)
    parser.add_argument("--vec", choices=("dummy", "native", "both"), default="both")
    args = parser.parse_args()
    torch.set_num_threads(1)
    vecs = ("dummy", "native") if args.vec == "both" else (args.vec,)
    modes = ("bare", "one-step", "default")
    rates: dict[tuple[str, str], list[float]] = {(v, m): [] for v in vecs for m in modes}
    for r in range(args.rounds):
        for vec, mode in rates:
            venv = _venv(vec, mode, args.n_envs, args.level, r)
            model = PPO("MlpPolicy", venv, n_steps=2048 // args.n_envs, batch_size=256, seed=r, device="cpu")
            model.learn(256)  # warm-up (compiles, allocates)
            t = time.perf_counter()
            model.learn(args.steps, reset_num_timesteps=False)
            rates[vec, mode].append(args.steps / (time.perf_counter() - t))
            venv.close()
    print(f"PPO n_envs={args.n_envs}, level {args.level}, {args.steps} steps x {args.rounds} rounds, medians:")
    for vec in vecs:
        bare = float(np.median(rates[vec, "bare"]))
        for mode in modes:
            vals = rates[vec, mode]
            med = float(np.median(vals))
            print(f"  {vec:>6} {mode:>9}: {med:7.0f} steps/s ({med / bare - 1:+.1%} vs bare)  "
                  f"rounds: {[round(v) for v in vals]}")


if __name__ == "__main__":
    main()
