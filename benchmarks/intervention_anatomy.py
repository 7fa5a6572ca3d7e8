"""Anatomy of a policy's interventions: which part of the filter acts, how hard, how fast the policy drives, how close.

Runs a policy deterministically through the default ``SafetyFilter`` (horizon layer) on held-out scenes and splits
every step by what the filter did: the plan kind (``qp``: the one-step QP's answer, verified; ``searched`` /
``backup`` / ``none``: the horizon layer's), the size of the correction ‖u_exec − u_prop‖ (physical units) and of
its v and ω parts, the proposed speed, and the clearance from the nearest obstacle at the step's start. Reported,
never asserted.

Usage::

    python benchmarks/intervention_anatomy.py --policy clf|PATH.zip [--residual clf] [--episodes 30] \
        [--seed 50000] [--level 1] [--json out.json]

A model trained with ``--observe-filter`` gets the feedback entries automatically (by its observation size).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from agents.evaluate import _wants_feedback, load_policy
from agents.factory import make_env
from agents.residual import residual_kwargs
from cbf_gym.control.horizon_layer import PLAN_KINDS


def _clearance(s: Any) -> float:
    """Clearance [m] of the robot disc from the nearest obstacle disc (inf without obstacles)."""
    if not s.obstacle_radii.size:
        return float("inf")
    centre = s.robot[:2] + s.lookahead * np.array([np.cos(s.robot[2]), np.sin(s.robot[2])])
    gaps = np.linalg.norm(s.obstacle_positions - centre, axis=1) - s.obstacle_radii - s.robot_radius
    return float(gaps.min())


def anatomy(policy_spec: str, episodes: int, seed: int, level: int,
            residual: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the episodes and return the figures (see the module docstring)."""
    kwargs = {"filtered": True, "env_kwargs": {"level": level}, "residual": residual}
    env = make_env("cbf_gym/UnicycleNav-v0", **kwargs)
    policy = load_policy(policy_spec, env, seed=seed)
    if _wants_feedback(policy, env):
        env.close()
        env = make_env("cbf_gym/UnicycleNav-v0", feedback_kwargs={"observe_filter": True}, **kwargs)
        policy = load_policy(policy_spec, env, seed=seed)
    rows, successes = [], 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done = False
        while not done:
            action, _ = policy.predict(obs, deterministic=True)
            clearance = _clearance(env.unwrapped.safety_state())
            obs, _, terminated, truncated, info = env.step(action)
            p, e = info["filter_proposed"], info["filter_executed"]
            rows.append((info["filter_intervened"], PLAN_KINDS.index(info["filter_plan"]), p[0], p[1], e[0], e[1],
                         info["filter_correction"], clearance))
            done = terminated or truncated
        successes += bool(info.get("is_success", False))
    env.close()
    r = np.array(rows, dtype=float)
    iv = r[:, 0] > 0
    v_max = env.unwrapped.params.robot.v_max
    out: dict[str, Any] = {
        "policy": policy_spec, "residual": residual, "level": level, "episodes": episodes, "seed": seed,
        "steps": len(r), "success_rate": successes / episodes, "intervention_rate": float(iv.mean()),
        "mean_correction": float(r[:, 6].mean()),
        "plan_share_of_interventions": {k: float((iv & (r[:, 1] == j)).sum() / max(iv.sum(), 1))
                                        for j, k in enumerate(PLAN_KINDS)},
        "proposed_speed_mean_abs": float(np.abs(r[:, 2]).mean()),
        "proposed_reverse_share": float((r[:, 2] < 0).mean()),
        "proposed_at_speed_limit_share": float((np.abs(r[:, 2]) > 0.95 * v_max).mean()),
    }
    if iv.any():
        out.update({
            "intervened_correction_median": float(np.median(r[iv, 6])),
            "intervened_dv_mean_abs": float(np.abs(r[iv, 4] - r[iv, 2]).mean()),
            "intervened_domega_mean_abs": float(np.abs(r[iv, 5] - r[iv, 3]).mean()),
            "intervened_clearance_median": float(np.median(r[iv, 7])),
        })
    if (~iv).any():
        out["free_clearance_median"] = float(np.median(r[~iv, 7]))
    return out


def main() -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", required=True, help="clf | clf-paper | PATH.zip")
    parser.add_argument("--residual", choices=("clf", "clf-paper"), default=None)
    parser.add_argument("--residual-scale", type=float, default=None)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=50_000)
    parser.add_argument("--level", type=int, default=1)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    residual = residual_kwargs({"residual": args.residual, "residual_scale": args.residual_scale})
    out = anatomy(args.policy, args.episodes, args.seed, args.level, residual)
    for key, value in out.items():
        print(f"{key:<36} {json.dumps(value) if isinstance(value, dict) else value}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
