"""Write every figure of the documentation site that no benchmark or experiment script writes.

Run from the repository root (about 30 s on 2 cores; needs the ``render`` extra)::

    python docs/scripts/make_figures.py            # all of them
    python docs/scripts/make_figures.py --only paper

The figures are committed, so the docs build never runs a simulation. Every image the pages show is listed
in :data:`FIGURES` (written here) or :data:`OTHER_SCRIPTS` (written by the benchmark or experiment that
measured it); ``tests/test_docs.py`` fails on an image in ``docs/`` or the README that is in neither.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

DOCS = Path(__file__).resolve().parent.parent
ROOT = DOCS.parent
IMG = DOCS / "img"
PAPER = IMG / "paper"

# the custom scene of notebooks/03_custom_scenarios.ipynb, as plain data
CUSTOM_SCENE = {
    "start": [0.0, 0.0, 0.0],
    "goal": [6.0, 0.5, 0.0],
    "obstacles": [
        {"position": [2.0, 0.3], "radius": 0.4},
        {"position": [3.5, -2.0], "radius": 0.35, "velocity": [0.0, 0.3]},
        {"waypoints": [[4.5, 2.0], [4.5, -1.5]], "speed": 0.4, "radius": 0.3, "loop": False},
    ],
}

# images written by other scripts of the repository (path relative to the root -> the command that writes it)
OTHER_SCRIPTS = {
    "benchmarks/results/vector.png": "python benchmarks/bench_vector.py",
    "benchmarks/results/stress.png": "python benchmarks/stress_filter.py --episodes 60",
    "benchmarks/results/stress_targets.png": "python benchmarks/stress_filter.py --episodes 200 --seed 60 ...",
    "docs/experiment/learning_curves.png": "python -m agents.experiment ... --out docs/experiment",
    "docs/experiment/intervention_rate.png": "python -m agents.experiment ... --out docs/experiment",
    "docs/experiment/signals/learning_curves.png": "python -m agents.collect ... --out docs/experiment/signals",
    "docs/experiment/signals/intervention_rate.png": "python -m agents.collect ... --out docs/experiment/signals",
    "docs/experiment/previous_ppo_500k/learning_curves.png": "python -m agents.experiment (0.1, one-step filter)",
    "docs/experiment/previous_ppo_500k/intervention_rate.png": "python -m agents.experiment (0.1, one-step filter)",
    "docs/experiment_300k/learning_curves.png": "python -m agents.experiment (0.1, one-step filter)",
    "docs/experiment_300k/intervention_rate.png": "python -m agents.experiment (0.1, one-step filter)",
    **{f"docs/img/interventions/{name}.png": "python docs/scripts/intervention_figures.py"
       for name in ("intervention_map", "correction_histogram", "rate_by_clearance", "plan_kinds", "filter_overlay")},
}


def _paper_runs() -> dict[str, object]:
    from cbf_gym.demo import RUNS, run_paper

    return {f"{scene}_{barrier}": tr for (scene, barrier), tr in zip(RUNS, run_paper(), strict=True)}


_RUNS: dict[str, object] = {}


def _runs() -> dict[str, object]:
    if not _RUNS:
        _RUNS.update(_paper_runs())
    return _RUNS


def _save(fig, path: Path, dpi: int = 110) -> None:
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def fig1_static_trajectories(path: Path) -> None:
    """The paper's Fig. 1: the static scene with the rear-axle CBF (a) and the traditional centre-point CBF (b)."""
    import matplotlib.pyplot as plt

    from cbf_gym.viz.plots import plot_trajectory

    runs = _runs()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
    plot_trajectory(runs["static_rear_axle"], ax=axes[0], label="(a) rear-axle CBF (the paper's)")
    plot_trajectory(runs["static_traditional"], ax=axes[1], label="(b) traditional centre-point CBF")
    _save(fig, path)


def fig2_static_signals(path: Path) -> None:
    """The paper's Fig. 2: v and ω with their bounds, V(t) and δ(t) in the static scene."""
    _signals(_runs()["static_rear_axle"], path)


def fig3_dynamic_snapshots(path: Path) -> None:
    """The paper's Fig. 3: the dynamic scene at t = 0, 1.6, 3.4 and 20 s."""
    from cbf_gym.viz.plots import plot_snapshots

    _save(plot_snapshots(_runs()["dynamic_rear_axle"], times=(0.0, 1.6, 3.4, 20.0)), path, dpi=100)


def fig4_dynamic_signals(path: Path) -> None:
    """The paper's Fig. 4: v, ω, V(t) and δ(t) in the dynamic scene."""
    _signals(_runs()["dynamic_rear_axle"], path)


def hocbf(path: Path) -> None:
    """Remark 3: the HOCBF with v fixed at 1 m/s is safe but cannot stop; it circles the goal."""
    import matplotlib.pyplot as plt

    from cbf_gym.viz.plots import plot_controls, plot_trajectory

    tr = _runs()["static_hocbf"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
    plot_trajectory(tr, ax=axes[0], label="HOCBF, v fixed at 1 m/s")
    plot_controls(tr, ax=axes[1])
    _save(fig, path)


def clearance(path: Path) -> None:
    """Clearance to every obstacle over time, static and dynamic scenes (rear-axle CBF)."""
    import matplotlib.pyplot as plt

    from cbf_gym.viz.plots import plot_barriers

    runs = _runs()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
    plot_barriers(runs["static_rear_axle"], ax=axes[0])
    plot_barriers(runs["dynamic_rear_axle"], ax=axes[1])
    axes[0].set_title("static scene")
    axes[1].set_title("dynamic scene")
    _save(fig, path)


def _signals(tr, path: Path) -> None:
    import matplotlib.pyplot as plt

    from cbf_gym.viz.plots import plot_clf, plot_controls, plot_slack

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.4), layout="constrained")
    plot_controls(tr, ax=axes[0])
    plot_clf(tr, ax=axes[1])
    plot_slack(tr, ax=axes[2])
    _save(fig, path)


def paper_summary(path: Path) -> None:
    """The summary lines of ``make demo`` (outcome, time to goal, clearance; solve times left out: machine noise)."""
    rows = []
    for tr in _runs().values():
        s = tr.summary()
        rows.append({k: s[k] for k in s if "solve" not in k and "time_us" not in k})
    path.write_text(json.dumps(rows, indent=2) + "\n")


def filtered_random(path: Path) -> None:
    """A uniformly random policy through the default SafetyFilter, level 1 (the README's picture)."""
    import gymnasium as gym
    import numpy as np

    import cbf_gym
    from cbf_gym.viz.media import record_rollout

    env = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", render_mode="rgb_array"))
    rng = np.random.default_rng(0)
    try:
        record_rollout(env, lambda _obs: rng.uniform(-1, 1, 2).astype(np.float32), path, seed=3,
                       max_steps=150, every=3)
    finally:
        env.close()


def custom_scene(path: Path) -> None:
    """The custom scene of notebook 03 (static, constant-velocity and segment obstacles) at t = 0."""
    import gymnasium as gym
    import imageio.v3 as iio

    import cbf_gym  # noqa: F401 (registers the ids)

    env = gym.make("cbf_gym/UnicycleNav-v0", **CUSTOM_SCENE, render_mode="rgb_array")
    env.reset(seed=0)
    try:
        iio.imwrite(path, env.render())
    finally:
        env.close()


# path relative to the repository root -> the function that writes it
FIGURES: dict[str, Callable[[Path], None]] = {
    "docs/img/paper/fig1_static_trajectories.png": fig1_static_trajectories,
    "docs/img/paper/fig2_static_signals.png": fig2_static_signals,
    "docs/img/dynamic_snapshots.png": fig3_dynamic_snapshots,
    "docs/img/paper/fig4_dynamic_signals.png": fig4_dynamic_signals,
    "docs/img/paper/hocbf.png": hocbf,
    "docs/img/paper/clearance.png": clearance,
    "docs/img/paper/summary.json": paper_summary,
    "docs/img/filtered_random.gif": filtered_random,
    "docs/img/custom_scene.png": custom_scene,
}
GROUPS = {"paper": [k for k in FIGURES if "/paper/" in k or "snapshots" in k],
          "media": ["docs/img/filtered_random.gif", "docs/img/custom_scene.png"]}


def main(argv: list[str] | None = None) -> int:
    """Write the figures; print each path."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=sorted(GROUPS), help="write one group only")
    parser.add_argument("--root", type=Path, default=ROOT, help="write below this folder instead of the repository")
    args = parser.parse_args(argv)
    for rel in GROUPS[args.only] if args.only else FIGURES:
        path = args.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        FIGURES[rel](path)
        print(path)
    return 0


if __name__ == "__main__":
    import os

    os.environ.setdefault("MPLBACKEND", "Agg")
    raise SystemExit(main())
