"""Write the example pictures of an intervention study into ``docs/img/interventions/``.

Run from the repository root (about 15 s on 2 cores; needs the ``render`` extra)::

    python docs/scripts/intervention_figures.py [--episodes 6] [--seed 0] [--out docs/img/interventions]

A greedy goal-seeker, blind to the obstacles, drives ``cbf_gym/SafeUnicycleNav-v0`` at level 2 (moving obstacles)
with the filter at its defaults (:func:`cbf_gym.viz.examples.intervention_examples`). Writes the four figures that
``python -m agents.evaluate ... --plot DIR`` writes (``intervention_map.png``, ``correction_histogram.png``,
``rate_by_clearance.png``, ``plan_kinds.png``) and ``filter_overlay.png`` (rendered frames with
:func:`cbf_gym.viz.draw_filter_overlay`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

OUT = Path(__file__).resolve().parent.parent / "img" / "interventions"


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    matplotlib.use("Agg")
    from cbf_gym.viz.examples import intervention_examples

    for name, path in intervention_examples(args.out, episodes=args.episodes, seed=args.seed).items():
        print(f"{name:<22} {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
