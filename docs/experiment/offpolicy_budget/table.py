"""Print this folder's per-run table and the targets check from records/*.json (written by agents.collect).

Usage: python docs/experiment/offpolicy_budget/table.py [FOLDER]    (default: this script's folder)

Every number comes from the records: the held-out evaluation (``eval["L<n>/on|off"]``) and the training totals
``agents.collect`` copied from each run's summary.json. The target (issue 19, level 1, default filter): success
>= 0.95, collisions 0, intervention rate <= 0.10, every seed; a miss is printed as how far off it is.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _f(value: float | None, fmt: str = ".3f") -> str:
    return "–" if value is None else format(value, fmt)


def main(folder: Path) -> None:
    """Print the table of the records in ``folder/records``."""
    records = [json.loads(p.read_text()) for p in sorted((folder / "records").glob("*.json"))]
    print("| run | level | success | collisions | intervention rate | mean correction | time to goal [s] "
          "| success / collisions, filter off | training collisions (episodes) | wall time [min] | steps/s "
          "| final λ |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in records:
        levels = sorted({k.split("/")[0] for k in r["eval"]})
        for i, level in enumerate(levels):
            on, off = r["eval"][f"{level}/on"], r["eval"][f"{level}/off"]
            train = (f"{r['train_collisions']:.0f} ({r['train_episodes']:.0f}) | {r['wall_time_s'] / 60:.1f} | "
                     f"{r['steps_per_s']:.0f} | {_f(r.get('lagrangian_lambda_final'), '.2f')}") if i == 0 \
                else " | | | "
            print(f"| `{r['name']}` | {level} | {on['success_rate']:.2f} | {on['collision_rate']:.2f} | "
                  f"{on['intervention_rate']:.3f} | {on['mean_correction']:.3f} | {_f(on['mean_time_to_goal'], '.1f')} "
                  f"| {off['success_rate']:.2f} / {off['collision_rate']:.2f} | {train} |")
    print()
    print("Against the level-1 target (success >= 0.95, collisions 0, intervention rate <= 0.10, default filter):")
    for r in records:
        on = r["eval"].get("L1/on")
        if on is None:
            continue
        misses = []
        if on["success_rate"] < 0.95:
            misses.append(f"success {on['success_rate']:.2f} (missed by {0.95 - on['success_rate']:.2f})")
        if on["collision_rate"] > 0:
            misses.append(f"collisions {on['collision_rate']:.2f}")
        if on["intervention_rate"] > 0.10:
            misses.append(f"intervention rate {on['intervention_rate']:.3f} (missed by "
                          f"{on['intervention_rate'] - 0.10:.3f})")
        print(f"- `{r['name']}`: " + ("met" if not misses else "; ".join(misses)))


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).parent)
