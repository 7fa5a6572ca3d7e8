"""Replay one collision of a trained model through the default filter and ask the escape oracle about it.

Runs ``MODEL`` (an SB3 SAC/TD3/PPO zip trained with ``--observe-filter``) deterministically through
``SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=LEVEL), observe_filter=True)`` from ``reset(seed=SEED)``
until the episode ends, prints the plan kind of every step (q = the QP's answer verified, s = searched, b = the
last verified plan's backup, n = none) and, at a collision, the oracle's verdict at the collision step, the first
infeasible step of the last run of them, and 0.5 s / 1 s / 2 s before (:func:`cbf_gym.control.escape.escape_report`).
Reported, never asserted.

Usage::

    python benchmarks/replay_collision.py MODEL --seed 50057 [--level 1]
"""

from __future__ import annotations

import argparse
import copy

import gymnasium as gym
import numpy as np
import stable_baselines3 as sb3

import cbf_gym
from cbf_gym.control.escape import EscapeOracle, escape_report, obstacle_track


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model")
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--level", type=int, default=1)
    parser.add_argument("--algo", choices=("sac", "td3", "ppo"), default="sac")
    args = parser.parse_args()
    model = getattr(sb3, args.algo.upper()).load(args.model, device="cpu")
    env = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=args.level), observe_filter=True)
    oracle = EscapeOracle.for_env(env, horizon=3.0)
    obs, _ = env.reset(seed=args.seed)
    world = env.unwrapped._world
    obstacles0 = copy.deepcopy(world.obstacles)
    poses, feasible, kinds = [], [], []
    collision = None
    while True:
        poses.append(world.state)
        action, _ = model.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(action)
        feasible.append(bool(info["filter_feasible"]))
        kinds.append(info["filter_plan"][0])
        if info["collision"]:
            collision = len(poses) - 1
            break
        if term or trunc:
            break
    print(f"{len(kinds)} steps, plan kinds: {''.join(kinds)}")
    if collision is None:
        print("no collision")
        return
    start = collision
    while start > 0 and not feasible[start - 1]:
        start -= 1
    track = obstacle_track(obstacles0, collision + oracle.steps + 1, world.dt)
    first = start if not feasible[collision] else None
    print(f"collision at step {collision}:",
          escape_report(oracle, np.array(poses), track, world.obstacles.radii, world.walls, collision, first))


if __name__ == "__main__":
    main()
