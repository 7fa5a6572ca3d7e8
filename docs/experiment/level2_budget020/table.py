"""Print a folder's per-run table, its means ± std, the target check and the multiplier history.

Usage::

    python docs/experiment/level2_budget020/table.py [FOLDER] [--level L2] [--success 0.90] [--collisions 0.005]
        [--interventions 0.20]

FOLDER defaults to this script's folder. Every number comes from files in FOLDER: ``records/*.json`` (written by
``agents.collect``: the held-out evaluation ``eval["L<n>/on|off"]`` and the training totals from each run's
``summary.json``) and ``lagrangian/<run>.csv`` (each run's ``lagrangian.csv``, one row per update of λ, copied
from the run folder). Means ± std are over seeds, std with ddof 0 as in ``agents.collect``. The target defaults
are issue 19's level-2 targets (success >= 0.90, collisions <= 0.5 %, intervention rate <= 0.20, default filter);
``--level L1 --success 0.95 --collisions 0 --interventions 0.10`` gives the level-1 full-action target.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np


def _f(value: float | None, fmt: str = ".3f") -> str:
    return "–" if value is None else format(value, fmt)


def _ms(values: list[float], fmt: str) -> str:
    arr = np.asarray(values, dtype=float)
    return f"{arr.mean():{fmt}} ± {arr.std():{fmt}}"


def main() -> None:
    """Print the tables of the records in ``folder/records``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folder", nargs="?", type=Path, default=Path(__file__).parent)
    p.add_argument("--level", default="L2")
    p.add_argument("--success", type=float, default=0.90)
    p.add_argument("--collisions", type=float, default=0.005)
    p.add_argument("--interventions", type=float, default=0.20)
    a = p.parse_args()
    records = [json.loads(f.read_text()) for f in sorted((a.folder / "records").glob("*.json"))]

    print("| run | level | success | collisions | intervention rate | mean correction | time to goal [s] "
          "| success / collisions, filter off | training collisions (episodes) | wall time [min] | steps/s "
          "| final λ |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    levels = sorted({k.split("/")[0] for r in records for k in r["eval"]}, key=lambda s: (s != a.level, s))
    for r in records:
        for i, level in enumerate(levels):
            on, off = r["eval"][f"{level}/on"], r["eval"][f"{level}/off"]
            train = (f"{r['train_collisions']:.0f} ({r['train_episodes']:.0f}) | {r['wall_time_s'] / 60:.1f} | "
                     f"{r['steps_per_s']:.0f} | {_f(r.get('lagrangian_lambda_final'), '.2f')}") if i == 0 \
                else " | | | "
            print(f"| `{r['name']}` | {level} | {on['success_rate']:.2f} | {on['collision_rate']:.2f} | "
                  f"{on['intervention_rate']:.3f} | {on['mean_correction']:.3f} | {_f(on['mean_time_to_goal'], '.1f')} "
                  f"| {off['success_rate']:.2f} / {off['collision_rate']:.2f} | {train} |")
    for level in levels:
        on = [r["eval"][f"{level}/on"] for r in records]
        off = [r["eval"][f"{level}/off"] for r in records]
        print(f"| mean ± std ({len(records)} seeds) | {level} | {_ms([e['success_rate'] for e in on], '.2f')} | "
              f"{_ms([e['collision_rate'] for e in on], '.2f')} | {_ms([e['intervention_rate'] for e in on], '.3f')} "
              f"| {_ms([e['mean_correction'] for e in on], '.3f')} | | "
              f"{_ms([e['success_rate'] for e in off], '.2f')} / {_ms([e['collision_rate'] for e in off], '.2f')} "
              f"| | | | |")
    print(f"\nTraining: {sum(r['train_collisions'] for r in records):.0f} collisions in "
          f"{sum(r['train_episodes'] for r in records):.0f} episodes.")

    print(f"\nAgainst the {a.level} target (success >= {a.success:.2f}, collisions <= {a.collisions:.3f}, "
          f"intervention rate <= {a.interventions:.2f}, default filter):")
    print("\n| run | success | collisions | intervention rate |\n|---|---|---|---|")

    def miss(d: float, fmt: str) -> str:
        return f"missed by {d:{fmt}}" if round(d, 3) > 0 else f"missed by {d:.5f}"

    def check(name: str, s: float, c: float, i: float, ss: str, cs: str, is_: str) -> None:
        cells = [f"{ss}, " + ("met" if s >= a.success else miss(a.success - s, ".2f")),
                 f"{cs}, " + ("met" if c <= a.collisions else miss(c - a.collisions, ".3f")),
                 f"{is_}, " + ("met" if i <= a.interventions else miss(i - a.interventions, ".3f"))]
        print(f"| {name} | " + " | ".join(cells) + " |")

    for r in records:
        on = r["eval"][f"{a.level}/on"]
        check(f"`{r['name']}`", on["success_rate"], on["collision_rate"], on["intervention_rate"],
              f"{on['success_rate']:.2f}", f"{on['collision_rate']:.2f}", f"{on['intervention_rate']:.3f}")
    on = [r["eval"][f"{a.level}/on"] for r in records]
    s, c, i = ([e[k] for e in on] for k in ("success_rate", "collision_rate", "intervention_rate"))
    check("mean ± std", float(np.mean(s)), float(np.mean(c)), float(np.mean(i)),
          _ms(s, ".2f"), _ms(c, ".3f"), _ms(i, ".3f"))

    rows = []
    for r in records:
        path = a.folder / "lagrangian" / f"{r['name']}.csv"
        if not path.exists():
            continue
        hist = list(csv.DictReader(path.open()))
        t = np.array([float(h["timesteps"]) for h in hist])
        lam = np.array([float(h["lambda"]) for h in hist])
        cost = np.array([float(h["episode_cost"]) for h in hist])
        limit = float(hist[0]["limit"])
        marks = [int(np.argmin(np.abs(t - q * t[-1]))) for q in (0.25, 0.5, 0.75, 1.0)]
        rows.append(f"| `{r['name']}` | {' / '.join(f'{t[m] / 1e3:.0f}k' for m in marks)} | "
                    f"{' / '.join(f'{lam[m]:.2f}' for m in marks)} | {' / '.join(f'{cost[m]:.3f}' for m in marks)} | "
                    f"{cost.min():.3f} | {int((cost <= limit).sum())} of {len(cost)} | {cost[-5:].mean():.3f} | "
                    f"{lam.max():.2f} |")
    if rows:
        print("\nHow λ moved (training cost: the mean per-episode cost of the exploring policy over the episodes "
              "that ended since the previous update):\n")
        print("| run | at steps | λ | training cost | lowest cost | updates at or under the limit "
              "| mean cost, last 5 updates | highest λ |")
        print("|---|---|---|---|---:|---:|---:|---:|")
        print("\n".join(rows))


if __name__ == "__main__":
    main()
