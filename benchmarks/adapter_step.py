"""One SB3 vector step, bare and through the default filter, back to back and with a policy forward between steps.

Why PPO pays more for the filter than the step benchmarks show: in ``collect_rollouts`` every env step follows a torch
forward of the policy, which evicts the caches the step's Python and compiled code ran from. This times
``VecEnvAdapter(...).step`` of the native vector env (bare, and under ``VectorSafetyFilter``, the default filter) with
the same clipped Gaussian actions (a fresh PPO policy's), once with the steps back to back and once with an SB3 PPO
``MlpPolicy`` forward before each step (not timed). Rounds are interleaved; medians over rounds [µs per vector step].
Reported, never asserted.

Usage::

    python benchmarks/adapter_step.py [--n-envs 8] [--steps 400] [--rounds 5] [--level 1]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.bench_ppo import _venv


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--level", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(1)
    modes = ("bare", "default")
    venvs = {m: _venv("native", m, args.n_envs, args.level, 0) for m in modes}
    policies = {m: PPO("MlpPolicy", v, seed=0, device="cpu").policy for m, v in venvs.items()}
    obs = {m: v.reset() for m, v in venvs.items()}
    rng = np.random.default_rng(0)
    actions = np.clip(rng.normal(0.0, 1.0, (args.rounds, args.steps, args.n_envs, 2)), -1, 1).astype(np.float32)
    print(f"VecEnvAdapter step, native env, n_envs={args.n_envs}, level {args.level}, {args.steps} steps x "
          f"{args.rounds} rounds, medians [us per vector step]:")
    for forward in (False, True):
        times: dict[str, list[float]] = {m: [] for m in modes}
        for r in range(args.rounds):
            for m, venv in venvs.items():
                total = 0.0
                for i in range(args.steps):
                    if forward:
                        with torch.no_grad():
                            policies[m](torch.as_tensor(obs[m]))
                    t = time.perf_counter()
                    obs[m], *_ = venv.step(actions[r, i])
                    total += time.perf_counter() - t
                times[m].append(total / args.steps * 1e6)
        bare, filt = (float(np.median(times[m])) for m in modes)
        label = "policy forward before each step" if forward else "steps back to back"
        print(f"  {label:>32}: bare {bare:6.0f}, default filter {filt:6.0f} (+{filt - bare:.0f})")


if __name__ == "__main__":
    main()
