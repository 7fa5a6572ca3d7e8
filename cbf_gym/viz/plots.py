"""Matplotlib figures of logged trajectories (the paper's Fig. 1–4). Plotting only reads data.

Every function takes a :class:`~cbf_gym.control.trajectory.Trajectory` and an optional ``ax``; matplotlib is
imported lazily so the rest of the package never needs it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cbf_gym.control.trajectory import Trajectory

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "plot_barriers",
    "plot_clf",
    "plot_controls",
    "plot_learning_curves",
    "plot_slack",
    "plot_snapshots",
    "plot_trajectory",
    "read_csv_columns",
    "save_paper_figures",
]


def _axes(ax: Axes | None, figsize: tuple[float, float] = (5.0, 4.0)) -> Axes:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, new = plt.subplots(figsize=figsize, layout="constrained")
    return new


def plot_trajectory(
    tr: Trajectory, ax: Axes | None = None, step: int | None = None, label: str | None = None
) -> Axes:
    """Path of the robot with obstacles, start and goal (Fig. 1 and 3).

    Args:
        tr: The trajectory.
        ax: Axes to draw into (new figure if ``None``).
        step: Draw the robot and obstacles as they were at this step (default: the last), with the
            past path only.
        label: Title (default: scenario and barrier kind).

    Returns:
        The axes.
    """
    from matplotlib.patches import Circle

    ax = _axes(ax)
    k = len(tr.states) - 1 if step is None else int(np.clip(step, 0, len(tr.states) - 1))
    states = tr.states[: k + 1]
    th = states[:, 2]
    centre = states[:, :2] + tr.lookahead * np.c_[np.cos(th), np.sin(th)]
    start, goal = tr.states[0], tr.goal
    for p, name in ((start, "start"), (goal, "goal")):
        c = p[:2] + tr.lookahead * np.array([np.cos(p[2]), np.sin(p[2])])
        ax.add_patch(Circle(c, tr.robot_radius, facecolor="silver", edgecolor="grey", alpha=0.6, zorder=1))
        ax.annotate(name, c, ha="center", va="center", fontsize=7)
    for i, r in enumerate(tr.obstacle_radii):
        path = tr.obstacle_positions[: k + 1, i]
        if np.ptp(path, axis=0).max() > 1e-9:
            ax.plot(path[:, 0], path[:, 1], "k-", lw=0.8, alpha=0.6)
        ax.add_patch(Circle(path[-1], r, color="black", alpha=0.85, zorder=2))
    ax.plot(states[:, 0], states[:, 1], "b-", lw=1.5, label="rear axle")
    ax.plot(centre[:, 0], centre[:, 1], "b:", lw=1.0, label="centre")
    ax.add_patch(Circle(centre[-1], tr.robot_radius, facecolor="red", edgecolor="darkred", alpha=0.7, zorder=3))
    ax.arrow(*states[-1, :2], 0.35 * np.cos(th[-1]), 0.35 * np.sin(th[-1]), width=0.02, color="darkred", zorder=4)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    dt = float(tr.t[1] - tr.t[0]) if len(tr.t) > 1 else 0.0
    ax.set_title(label or f"{tr.scenario} — {tr.barrier} CBF, t = {k * dt:.1f} s")
    ax.legend(loc="lower right", fontsize=7)
    pts = np.vstack([tr.states[:, :2], tr.goal[None, :2], tr.obstacle_positions.reshape(-1, 2)])
    pad = 0.8
    ax.set_xlim(pts[:, 0].min() - pad, pts[:, 0].max() + pad)
    ax.set_ylim(pts[:, 1].min() - pad, pts[:, 1].max() + pad)
    ax.grid(alpha=0.3)
    return ax


def plot_controls(tr: Trajectory, ax: Axes | None = None) -> Axes:
    """v(t) and ω(t) with their bounds dashed (Fig. 2a and 4a)."""
    ax = _axes(ax)
    t = tr.t[:-1]
    ax.plot(t, tr.u[:, 0], "C0-", label="v [m/s]")
    ax.plot(t, tr.u[:, 1], "C1-", label="ω [rad/s]")
    for bound, color in ((tr.v_max, "C0"), (tr.omega_max, "C1")):
        ax.axhline(bound, color=color, ls="--", lw=0.8)
        ax.axhline(-bound, color=color, ls="--", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("control")
    ax.set_title("control inputs")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return ax


def plot_clf(tr: Trajectory, ax: Axes | None = None, log: bool = True) -> Axes:
    """V(t) (Fig. 2b and 4b)."""
    ax = _axes(ax)
    ax.plot(tr.t[:-1], tr.V, "C2-")
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("V")
    ax.set_title("control Lyapunov function")
    ax.grid(alpha=0.3, which="both")
    return ax


def plot_slack(tr: Trajectory, ax: Axes | None = None) -> Axes:
    """δ(t), the CLF relaxation (Fig. 2c and 4c)."""
    ax = _axes(ax)
    ax.plot(tr.t[:-1], tr.delta, "C3-")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("δ")
    ax.set_title("relaxation variable")
    ax.grid(alpha=0.3)
    return ax


def plot_barriers(tr: Trajectory, ax: Axes | None = None) -> Axes:
    """Clearance to every obstacle over time, on the true geometry [m]."""
    ax = _axes(ax)
    for i in range(tr.clearance.shape[1]):
        ax.plot(tr.t[:-1], tr.clearance[:, i], label=f"obstacle {i}")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("clearance [m]")
    ax.set_title("distance to obstacles")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return ax


def plot_snapshots(tr: Trajectory, times: Sequence[float] = (0.0, 1.6, 3.4, 20.0)) -> Figure:
    """The scene at several times side by side (Fig. 3).

    Args:
        tr: The trajectory.
        times: Snapshot times [s]; later than the run's end shows its last step.

    Returns:
        The figure.
    """
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(times), figsize=(4.0 * len(times), 3.6), layout="constrained")
    dt = float(tr.t[1] - tr.t[0]) if len(tr.t) > 1 else 1.0
    for ax, t in zip(np.atleast_1d(axes), times, strict=True):
        k = round(t / dt)
        shown = min(k, len(tr.states) - 1) * dt
        plot_trajectory(tr, ax=ax, step=k, label=f"t = {t:.1f} s" + ("" if abs(shown - t) < 1e-9 else
                                                                         f" (ended at {shown:.1f} s)"))
    return fig


def save_paper_figures(tr: Trajectory, out_dir: str | Path, prefix: str | None = None) -> list[Path]:
    """Write the paper's figures of one run as PNGs.

    Files: ``<prefix>_trajectory.png``, ``<prefix>_controls.png``, ``<prefix>_clf.png``,
    ``<prefix>_slack.png``, ``<prefix>_clearance.png`` (and ``<prefix>_snapshots.png`` for runs
    with moving obstacles).

    Args:
        tr: The trajectory.
        out_dir: Folder (created if needed).
        prefix: File prefix (default ``<scenario>_<barrier>``).

    Returns:
        The written paths.
    """
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prefix = prefix or f"{tr.scenario}_{tr.barrier}"
    written: list[Path] = []
    plots: dict[str, Any] = {
        "trajectory": plot_trajectory,
        "controls": plot_controls,
        "clf": plot_clf,
        "slack": plot_slack,
        "clearance": plot_barriers,
    }
    for name, fn in plots.items():
        ax = fn(tr)
        path = out / f"{prefix}_{name}.png"
        ax.figure.savefig(path, dpi=110)
        plt.close(ax.figure)
        written.append(path)
    if np.ptp(tr.obstacle_positions, axis=0).max(initial=0.0) > 1e-9:
        fig = plot_snapshots(tr)
        path = out / f"{prefix}_snapshots.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        written.append(path)
    return written


def read_csv_columns(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a numeric CSV (such as ``agents.train``'s ``episodes.csv``) as float arrays."""
    import csv

    with Path(path).open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return {}
    return {key: np.array([float(r[key]) for r in rows]) for key in rows[0]}


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or y.size < window:
        return y
    kernel = np.ones(window) / window
    head = np.cumsum(y[: window - 1]) / np.arange(1, window)
    return np.concatenate([head, np.convolve(y, kernel, mode="valid")])


def plot_learning_curves(
    runs: dict[str, dict[str, np.ndarray]],
    keys: Sequence[str] = ("return", "cost", "intervention_rate", "success"),
    x: str = "timesteps",
    window: int = 20,
) -> Figure:
    """Learning curves of several training runs, one panel per metric (running mean over episodes).

    Args:
        runs: Run label → columns (e.g. from :func:`read_csv_columns` of ``episodes.csv``).
        keys: Columns to plot, one panel each.
        x: Column used as the x axis.
        window: Running-mean window [episodes].

    Returns:
        The figure.
    """
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 3.4), layout="constrained")
    for ax, key in zip(np.atleast_1d(axes), keys, strict=True):
        for label, cols in runs.items():
            if key in cols and x in cols and cols[key].size:
                ax.plot(cols[x], _smooth(cols[key], window), label=label)
        ax.set_xlabel(x)
        ax.set_title(key.replace("_", " "))
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 3))
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=7)
    return fig
