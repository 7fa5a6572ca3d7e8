"""SB3 PPO throughput with and without the filter: ``make_vec_env(n_envs)``, 1 torch thread, interleaved rounds.

For each round, PPO (MlpPolicy) learns ``--steps`` steps on ``cbf_gym/UnicycleNav-v0`` (bare), on
``cbf_gym/SafeUnicycleNav-v0`` with ``horizon=0`` (the one-step filter) and on ``cbf_gym/SafeUnicycleNav-v0`` (the
default filter, horizon layer); the report is the median steps/s of each over the rounds.

Usage::

    python benchmarks/bench_ppo.py [--n-envs 8] [--steps 16384] [--rounds 3] [--level 1]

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

import cbf_gym  # noqa: F401  (registers the ids)


def _env_id(mode: str) -> str | gym.envs.registration.EnvSpec:
    if mode == "bare":
        return "cbf_gym/UnicycleNav-v0"
    spec = gym.spec("cbf_gym/SafeUnicycleNav-v0")
    if mode == "one-step":
        wrapper = dataclasses.replace(spec.additional_wrappers[0], kwargs={"horizon": 0.0})
        spec = dataclasses.replace(spec, additional_wrappers=(wrapper,))
    return spec


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=16384)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--level", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rates: dict[str, list[float]] = {m: [] for m in ("bare", "one-step", "default")}
    for r in range(args.rounds):
        for mode in rates:
            env_id = _env_id(mode)
            venv = make_vec_env(lambda env_id=env_id: gym.make(env_id, level=args.level), n_envs=args.n_envs, seed=r)
            model = PPO("MlpPolicy", venv, n_steps=2048 // args.n_envs, batch_size=256, seed=r, device="cpu")
            model.learn(256)  # warm-up (compiles, allocates)
            t = time.perf_counter()
            model.learn(args.steps, reset_num_timesteps=False)
            rates[mode].append(args.steps / (time.perf_counter() - t))
            venv.close()
    bare = float(np.median(rates["bare"]))
    print(f"PPO n_envs={args.n_envs}, level {args.level}, {args.steps} steps x {args.rounds} rounds, medians:")
    for mode, vals in rates.items():
        med = float(np.median(vals))
        print(f"  {mode:>9}: {med:7.0f} steps/s ({med / bare - 1:+.1%} vs bare)  rounds: {[round(v) for v in vals]}")


if __name__ == "__main__":
    main()
