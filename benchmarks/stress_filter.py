"""Safety, measured: a uniformly random policy with and without the safety filter.

For each level of ``cbf_gym/UnicycleNav-v0`` (level 2 is the reference study's setting: 8 bouncing
obstacles up to 1 m/s, in an 8 × 8 m walled arena), runs N episodes of a uniformly random policy
(i) unfiltered, (ii) through the filter with the maximin fallback and (iii) through the filter
braking on infeasibility. Collisions are counted from the env's during-step geometry check. The key
claim checked: **no collision in any episode in which every QP was feasible**. Reported, never asserted.

Usage::

    python benchmarks/stress_filter.py [--episodes 200] [--levels 0 1 2 2-slow] [--out benchmarks/results]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.evaluate import EpisodeRecord, evaluate
from agents.factory import make_env
from agents.policies import RandomPolicy

ENV_ID = "cbf_gym/UnicycleNav-v0"
SETTINGS: dict[str, dict[str, Any]] = {
    "0": {"level": 0},
    "1": {"level": 1},
    "2": {"level": 2},
    # Level 2 with the slow obstacles of the reference study's second figure (<= 0.25 m/s).
    "2-slow": {"level": 2, "max_speed": 0.25},
}
MODES = ("off", "fallback", "brake")


@dataclass(frozen=True)
class Cell:
    """One (setting, mode) measurement."""

    setting: str
    mode: str
    episodes: int
    collision_rate: float
    episodes_with_infeasible: int
    infeasible_step_rate: float
    collisions_all_feasible: int
    collisions_after_infeasible: int
    worst_penetration_m: float
    success_rate: float
    intervention_rate: float
    seconds: float


def run_cell(setting: str, mode: str, episodes: int, seed: int) -> Cell:
    """Measure one cell (random policy, seeds ``seed … seed + episodes − 1``)."""
    t0 = time.perf_counter()
    env_kwargs = SETTINGS[setting]
    filter_kwargs = None if mode == "off" else {"on_infeasible": mode}
    env = make_env(ENV_ID, filtered=mode != "off", env_kwargs=env_kwargs, filter_kwargs=filter_kwargs)
    policy = RandomPolicy(env.action_space, seed=seed)
    recs: list[EpisodeRecord] = evaluate(env, policy, episodes, seed=seed, progress=False)
    env.close()
    steps = sum(r.steps for r in recs)
    collided = [r for r in recs if r.collision]
    return Cell(
        setting=setting,
        mode=mode,
        episodes=episodes,
        collision_rate=len(collided) / episodes,
        episodes_with_infeasible=sum(r.infeasible > 0 for r in recs),
        infeasible_step_rate=sum(r.infeasible for r in recs) / max(steps, 1),
        collisions_all_feasible=sum(r.infeasible == 0 for r in collided) if mode != "off" else len(collided),
        collisions_after_infeasible=sum(r.collided_after_infeasible for r in collided),
        worst_penetration_m=float(min((r.min_clearance for r in collided), default=0.0)),
        success_rate=sum(r.success for r in recs) / episodes,
        intervention_rate=sum(r.interventions for r in recs) / max(steps, 1),
        seconds=time.perf_counter() - t0,
    )


def report(cells: list[Cell]) -> str:
    """Markdown table of the cells."""
    head = ("| setting | filter | episodes | collision rate | episodes w/ infeasible QP | infeasible steps "
            "| collisions with all QPs feasible | collisions after an infeasible QP | worst penetration [m] "
            "| success | intervention rate |")
    lines = [head, "|" + "---|" * 11]
    for c in cells:
        lines.append(
            f"| {c.setting} | {c.mode} | {c.episodes} | {c.collision_rate:.1%} | {c.episodes_with_infeasible} "
            f"| {c.infeasible_step_rate:.2%} | {c.collisions_all_feasible if c.mode != 'off' else 'n/a'} "
            f"| {c.collisions_after_infeasible if c.mode != 'off' else 'n/a'} | {c.worst_penetration_m:+.3f} "
            f"| {c.success_rate:.1%} | {c.intervention_rate:.1%} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the protocol and write ``stress.md`` / ``stress.json``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--levels", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args(argv)
    jobs = [(s, m) for s in args.levels for m in args.modes]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [pool.submit(run_cell, s, m, args.episodes, args.seed) for s, m in jobs]
        cells = [f.result() for f in futures]
    table = report(cells)
    header = (f"Random policy, {args.episodes} episodes per cell (seeds {args.seed}…{args.seed + args.episodes - 1}), "
              f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
              f"{time.perf_counter() - t0:.0f} s in all.\n"
              f"Settings: {json.dumps(SETTINGS)}\n")
    print(header)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "stress.md").write_text(header + "\n" + table + "\n")
    (args.out / "stress.json").write_text(json.dumps([c.__dict__ for c in cells], indent=2) + "\n")
    claim = all(c.collisions_all_feasible == 0 for c in cells if c.mode != "off")
    print(f"\nclaim 'no collision in an episode whose QPs were all feasible': {'holds' if claim else 'VIOLATED'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
