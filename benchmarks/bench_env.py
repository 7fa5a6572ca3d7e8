"""Environment throughput: cbf-gym's ids side by side with CartPole-v1 and Pendulum-v1.

Every env is built with ``gym.make`` (so all carry the same wrapper stack: PassiveEnvChecker,
OrderEnforcing, TimeLimit) and driven by pre-sampled random actions. Step time excludes resets,
which are timed separately; the rounds interleave the envs so that machine noise hits them alike,
and the table reports medians over the rounds. Reported, never asserted.

Usage:
    .venv/bin/python benchmarks/bench_env.py [--steps 5000] [--repeats 7]
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import cbf_gym  # noqa: F401  (registers the ids)

CASES: list[tuple[str, str, dict[str, Any]]] = [
    ("CartPole-v1", "CartPole-v1", {}),
    ("Pendulum-v1", "Pendulum-v1", {}),
    ("cbf_gym/PaperStatic-v0", "cbf_gym/PaperStatic-v0", {}),
    ("cbf_gym/PaperDynamic-v0", "cbf_gym/PaperDynamic-v0", {}),
    ("cbf_gym/UnicycleNav-v0 (level 1: 5 crossing)", "cbf_gym/UnicycleNav-v0", {}),
    ("UnicycleNav-v0 level=0 (4 static)", "cbf_gym/UnicycleNav-v0", {"level": 0}),
    ("UnicycleNav-v0 n_obstacles=8 (8 crossing)", "cbf_gym/UnicycleNav-v0", {"n_obstacles": 8}),
    ("UnicycleNav-v0 level=2 (8 bouncing)", "cbf_gym/UnicycleNav-v0", {"level": 2}),
]


@dataclass
class Case:
    """One env under test and its timings per round."""

    label: str
    env: gym.Env[Any, Any]
    actions: list[Any]
    step_us: list[float] = field(default_factory=list)
    reset_us: list[float] = field(default_factory=list)
    episode_len: list[float] = field(default_factory=list)


def run_round(case: Case, steps: int) -> None:
    """``steps`` steps with resets on episode end; step and reset time kept apart."""
    env, acts = case.env, case.actions
    step = env.step
    t_step = t_reset = 0.0
    resets = 0
    t0 = time.perf_counter()
    for i in range(steps):
        _, _, terminated, truncated, _ = step(acts[i])
        if terminated or truncated:
            t1 = time.perf_counter()
            t_step += t1 - t0
            env.reset()
            t0 = time.perf_counter()
            t_reset += t0 - t1
            resets += 1
    t_step += time.perf_counter() - t0
    case.step_us.append(t_step / steps * 1e6)
    case.reset_us.append(t_reset / max(resets, 1) * 1e6)
    case.episode_len.append(steps / max(resets, 1))


def main() -> None:
    """Run the benchmark and print a markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="steps per round and env")
    parser.add_argument("--repeats", type=int, default=7, help="rounds (the table shows medians)")
    args = parser.parse_args()
    cases = []
    for label, env_id, kwargs in CASES:
        env = gym.make(env_id, **kwargs)
        env.reset(seed=0)
        env.action_space.seed(0)
        cases.append(Case(label, env, [env.action_space.sample() for _ in range(args.steps)]))
    for case in cases:  # warm-up
        run_round(case, min(500, args.steps))
        case.step_us.clear(), case.reset_us.clear(), case.episode_len.clear()
    for _ in range(args.repeats):
        for case in cases:
            run_round(case, args.steps)
    base = statistics.median(cases[0].step_us)
    print(f"numpy {np.__version__}, gymnasium {gym.__version__}; {args.repeats} rounds × {args.steps} steps, "
          "random actions, medians\n")
    print("| env | step [µs] | steps/s | × CartPole step | reset [µs] | mean episode [steps] |")
    print("|---|---:|---:|---:|---:|---:|")
    for case in cases:
        us = statistics.median(case.step_us)
        print(f"| {case.label} | {us:.1f} | {1e6 / us:,.0f} | {us / base:.2f} | "
              f"{statistics.median(case.reset_us):.0f} | {statistics.median(case.episode_len):.0f} |")
    for case in cases:
        case.env.close()


if __name__ == "__main__":
    main()
