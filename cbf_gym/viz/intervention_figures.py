"""The four figures of an intervention study, drawn from :class:`~cbf_gym.viz.interventions.InterventionRecord` data.

Plotting only reads records (:mod:`cbf_gym.viz.interventions` collects and bins them); matplotlib is imported
lazily. Every ``plot_*`` function draws into axes you pass (or a new figure) and returns them;
:func:`save_intervention_figures` draws all four in :data:`STYLE` and writes PNGs (``matplotlib.rc_context(STYLE)``
gives your own figures the same look). What each shows is listed in :mod:`cbf_gym.viz.interventions`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from cbf_gym.core.certificates import Walls
from cbf_gym.viz.interventions import (
    CLEARANCE_EDGES,
    PLAN_COLOURS,
    PLAN_KINDS,
    InterventionRecord,
    correction_components,
    plan_kind_counts,
    rate_by_clearance,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = [
    "FIGURES",
    "STYLE",
    "plot_correction_histogram",
    "plot_intervention_map",
    "plot_plan_kinds",
    "plot_rate_by_clearance",
    "save_intervention_figures",
]

FIGURES = ("intervention_map", "correction_histogram", "rate_by_clearance", "plan_kinds")
STYLE = {"font.size": 9, "axes.titlesize": 10, "axes.grid": True, "grid.alpha": 0.3, "axes.spines.top": False,
          "axes.spines.right": False, "legend.fontsize": 8, "legend.frameon": False}


def _episodes(records: Sequence[InterventionRecord]) -> list[list[InterventionRecord]]:
    out: dict[int, list[InterventionRecord]] = {}
    for r in records:
        out.setdefault(r.episode, []).append(r)
    return list(out.values())


def _walls(ax: Axes, walls: Walls | None) -> list[tuple[str, float]]:
    """Draw wall lines; return the axis-aligned ones as ("x"|"y", position [m]) for the limits."""
    sides: list[tuple[str, float]] = []
    if walls is None:
        return sides
    for (nx, ny), d in zip(walls.normals.tolist(), walls.offsets.tolist(), strict=True):
        ax.axline((nx * d, ny * d), (nx * d - ny, ny * d + nx), color="0.25", lw=2.0, zorder=1)
        if abs(nx) == 1.0 and ny == 0.0:
            sides.append(("x", d / nx))
        elif abs(ny) == 1.0 and nx == 0.0:
            sides.append(("y", d / ny))
    return sides


def plot_intervention_map(records: Sequence[InterventionRecord], ax: Axes | None = None) -> Axes:
    """The arena with a marker at every intervened step, coloured by ‖Δu‖ (its collection's gid: "interventions")."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 6.0), layout="constrained")
    xs: list[NDArray[np.float64]] = []
    ys: list[NDArray[np.float64]] = []
    episodes = _episodes(records)
    faint = max(0.12, 0.45 / math.sqrt(max(len(episodes), 1)))  # obstacle paths: fainter as episodes pile up
    for k, episode in enumerate(episodes):
        path = np.array([(r.x, r.y) for r in episode])
        xs.append(path[:, 0])
        ys.append(path[:, 1])
        ax.plot(path[:, 0], path[:, 1], color="0.45", lw=0.9, alpha=0.8, zorder=2,
                label="robot path" if k == 0 else None)
        obstacles = np.stack([r.obstacles for r in episode]) if episode[0].obstacles.size else np.zeros((0, 0, 2))
        for i in range(obstacles.shape[1]):
            ax.plot(obstacles[:, i, 0], obstacles[:, i, 1], color="tab:red", lw=0.6, alpha=faint, zorder=1,
                    label="obstacle paths" if k == 0 and i == 0 else None)
            ax.add_patch(Circle(tuple(obstacles[0, i]), float(episode[0].obstacle_radii[i]), fill=False,
                                ec="tab:red", lw=0.5, alpha=faint, zorder=1))
            xs.append(obstacles[:, i, 0])
            ys.append(obstacles[:, i, 1])
        ax.plot(path[0, 0], path[0, 1], "^", color="black", ms=6, zorder=4, label="start" if k == 0 else None)
        ax.plot(*episode[0].goal, "*", color="tab:green", ms=11, zorder=4, mec="darkgreen",
                label="goal" if k == 0 else None)
        xs.append(np.array([episode[0].goal[0]]))
        ys.append(np.array([episode[0].goal[1]]))
    hit = [r for r in records if r.intervened]
    corr = np.array([r.correction for r in hit])
    points = ax.scatter([r.x for r in hit], [r.y for r in hit], c=corr, cmap="plasma", s=14, zorder=3,
                        edgecolors="none", vmin=0.0, vmax=float(corr.max()) if len(corr) else 1.0,
                        label="intervened step")
    points.set_gid("interventions")
    cbar = ax.figure.colorbar(points, ax=ax, shrink=0.8, pad=0.02)
    cbar.set_label("correction ‖Δu‖  (Δv [m/s], Δω [rad/s])")
    sides = _walls(ax, records[0].walls) if records else []
    allx, ally = np.concatenate(xs) if xs else np.zeros(1), np.concatenate(ys) if ys else np.zeros(1)
    lo_x = min([float(allx.min())] + [p for a, p in sides if a == "x"]) - 0.3
    hi_x = max([float(allx.max())] + [p for a, p in sides if a == "x"]) + 0.3
    lo_y = min([float(ally.min())] + [p for a, p in sides if a == "y"]) - 0.3
    hi_y = max([float(ally.max())] + [p for a, p in sides if a == "y"]) + 0.3
    ax.set_xlim(lo_x, hi_x)
    ax.set_ylim(lo_y, hi_y)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"where the filter intervened: {len(hit)} of {len(records)} steps, {len(episodes)} episode(s)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=5, fontsize=7)
    return ax


def plot_correction_histogram(records: Sequence[InterventionRecord], axes: Sequence[Axes] | None = None,
                              bins: int = 30) -> tuple[Axes, Axes]:
    """Histograms of Δv [m/s] and Δω [rad/s] over the intervened steps (left, right)."""
    import matplotlib.pyplot as plt

    if axes is None:
        _, new = plt.subplots(1, 2, figsize=(8.0, 3.4), layout="constrained")
        axes = tuple(new)
    dv, dw = correction_components(records)
    for ax, values, name, unit, colour in ((axes[0], dv, "Δv", "m/s", "#4c78a8"),
                                           (axes[1], dw, "Δω", "rad/s", "#f58518")):
        if len(values):
            ax.hist(values, bins=bins, color=colour, alpha=0.85)
        else:
            ax.text(0.5, 0.5, "no interventions", ha="center", va="center", transform=ax.transAxes)
        ax.axvline(0.0, color="0.3", lw=0.8)
        ax.set_xlabel(f"{name} = executed − proposed [{unit}]")
        ax.set_ylabel("intervened steps")
        ax.set_title(f"{name}: median {np.median(values):+.2f} {unit}" if len(values) else name)
    axes[0].figure.suptitle(f"correction per intervened step ({len(dv)} steps)", fontsize=10)
    return axes[0], axes[1]


def _bin_name(lo: float, hi: float) -> str:
    if math.isinf(lo):
        return f"< {hi:g}"
    if math.isinf(hi):
        return f"≥ {lo:g}"
    return f"{lo:g}–{hi:g}"


def plot_rate_by_clearance(records: Sequence[InterventionRecord], ax: Axes | None = None,
                           edges: Sequence[float] = CLEARANCE_EDGES) -> Axes:
    """Intervened share of the steps per bin of nearest-obstacle clearance [m], each bar labelled with its steps."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.2, 3.6), layout="constrained")
    data = rate_by_clearance(records, edges)
    e = data.edges
    names = [_bin_name(a, b) for a, b in zip(e[:-1].tolist(), e[1:].tolist(), strict=True)]
    pos = np.arange(len(names))
    rate = np.nan_to_num(data.rate, nan=0.0)
    bars = ax.bar(pos, rate, color="#4c78a8", alpha=0.85, width=0.8)
    for bar, n in zip(bars, data.steps.tolist(), strict=True):
        ax.annotate(f"n={n}", (bar.get_x() + bar.get_width() / 2, bar.get_height()), xytext=(0, 2),
                    textcoords="offset points", ha="center", va="bottom", fontsize=7, color="0.3")
    ax.set_xticks(pos, names, rotation=30)
    ax.set_ylim(0.0, min(1.0, max(float(rate.max(initial=0.0)) * 1.2, 0.05)) + 0.05)
    ax.set_xlabel("clearance to the nearest obstacle at the step's start [m]")
    ax.set_ylabel("intervention rate [share of steps]")
    ax.set_title(f"intervention rate by distance to the nearest obstacle ({int(data.steps.sum())} steps)")
    return ax


def plot_plan_kinds(records: Sequence[InterventionRecord], axes: Sequence[Axes] | None = None,
                    bin_seconds: float = 1.0) -> tuple[Axes, Axes]:
    """The plan kind of every step: one row per episode (upper), the share of each kind per time bin (lower)."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    if axes is None:
        _, new = plt.subplots(2, 1, figsize=(7.0, 4.8), sharex=True, layout="constrained",
                              gridspec_kw={"height_ratios": (1.2, 1.0)})
        axes = tuple(new)
    top, bottom = axes[0], axes[1]
    dt = min((b.time - a.time for a, b in itertools.pairwise(records)
              if b.episode == a.episode and b.time > a.time), default=0.1)
    episodes = _episodes(records)
    for row, episode in enumerate(episodes):
        for kind in PLAN_KINDS:
            spans = [(r.time, dt) for r in episode if (r.plan if r.plan in PLAN_KINDS else "none") == kind]
            if spans:
                top.broken_barh(spans, (row - 0.4, 0.8), facecolors=PLAN_COLOURS[kind], edgecolor="none")
    top.set_ylim(len(episodes) - 0.5, -0.5)
    top.set_ylabel("episode")
    top.grid(False)
    top.set_title("plan kind per step (horizon layer)", loc="left")
    top.legend(handles=[Patch(color=PLAN_COLOURS[k], label=k) for k in PLAN_KINDS], ncol=4, loc="lower right",
               bbox_to_anchor=(1.0, 1.0), fontsize=7, borderaxespad=0.2)
    edges, counts = plan_kind_counts(records, bin_seconds)
    total = np.maximum(sum(counts.values()), 1)
    base = np.zeros(len(edges) - 1)
    for kind in PLAN_KINDS:
        share = counts[kind] / total
        bottom.bar(edges[:-1], share, width=bin_seconds, bottom=base, align="edge", color=PLAN_COLOURS[kind],
                   edgecolor="white", lw=0.3)
        base += share
    bottom.set_ylim(0.0, 1.0)
    bottom.set_xlim(0.0, float(edges[-1]))
    bottom.set_xlabel("episode time [s]")
    bottom.set_ylabel(f"share of steps per {bin_seconds:g} s")
    return top, bottom


def save_intervention_figures(records: Sequence[InterventionRecord], out_dir: str | Path, dpi: int = 120
                              ) -> dict[str, Path]:
    """Write the four figures as PNGs into ``out_dir`` (created if missing).

    Args:
        records: The steps (any number of episodes; at least one step).
        out_dir: Output folder.
        dpi: Resolution [dots per inch].

    Returns:
        ``{name: path}`` for each name of :data:`FIGURES` (``<name>.png``).
    """
    import matplotlib

    if len(records) == 0:
        raise ValueError("records must hold at least one step")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    with matplotlib.rc_context(STYLE):
        import matplotlib.pyplot as plt

        for name, draw in (("intervention_map", plot_intervention_map),
                           ("correction_histogram", plot_correction_histogram),
                           ("rate_by_clearance", plot_rate_by_clearance), ("plan_kinds", plot_plan_kinds)):
            result = draw(records)
            fig = (result[0] if isinstance(result, tuple) else result).figure
            paths[name] = out / f"{name}.png"
            fig.savefig(paths[name], dpi=dpi)
            plt.close(fig)
    return paths
