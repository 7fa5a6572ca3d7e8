"""The data of an intervention study: where, how hard, how close and by which plan the filter stepped in.

An :class:`InterventionRecord` per step holds what the figures of :mod:`cbf_gym.viz.intervention_figures` need,
read from the step's ``info`` (the ``filter_*`` keys of :class:`cbf_gym.SafetyFilter`) and the
:class:`~cbf_gym.safety_state.SafetyState` the filter decided on (the one *before* the step).
:class:`InterventionLog` collects them with one call per step; :func:`records_from_rollout` turns lists of states
and infos into records; :func:`correction_components`, :func:`rate_by_clearance` and :func:`plan_kind_counts` give
the numbers behind the figures. Nothing here reads an env or a filter object, and nothing imports matplotlib.

Logging your own rollout::

    from cbf_gym.viz import InterventionLog, save_intervention_figures

    log = InterventionLog()
    obs, _ = env.reset(seed=0)
    while True:
        state = env.unwrapped.safety_state()        # what the filter sees before the step
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        log.add(state, info)                        # a new episode starts by itself after a reset
        if terminated or truncated:
            break
    save_intervention_figures(log.records, "figures/")   # four PNGs, {name: path}

The four figures:

- ``intervention_map``: the arena, the robot's paths (grey), the obstacles' paths (faint red), start (triangle) and
  goal (star) of each episode, and a marker at every intervened step coloured by the correction ‖Δu‖;
- ``correction_histogram``: Δv = v_executed − v_proposed [m/s] and Δω [rad/s] over the intervened steps;
- ``rate_by_clearance``: the share of steps with an intervention per bin of distance to the nearest obstacle
  [m] (surface to surface at the step's start), each bar labelled with its step count;
- ``plan_kinds``: the horizon layer's plan kind (``qp`` / ``searched`` / ``backup`` / ``none``) over episode time:
  one row per episode above, the share of each kind per time bin below.

Example:
    >>> import numpy as np
    >>> from cbf_gym.safety_state import SafetyState
    >>> s = SafetyState(time=0.0, robot=np.zeros(3), goal=np.array([3.0, 0.0, 0.0]), robot_radius=0.25,
    ...                 lookahead=0.15, obstacle_positions=np.array([[1.0, 0.0]]), obstacle_velocities=np.zeros((1, 2)),
    ...                 obstacle_radii=np.array([0.4]), previous_action=np.zeros(2), walls=None,
    ...                 v_max=2.0, omega_max=1.5, dt=0.1)
    >>> info = {"filter_proposed": np.array([2.0, 0.0]), "filter_executed": np.array([0.5, 0.3]),
    ...         "filter_correction": 1.53, "filter_intervened": True, "filter_plan": "qp"}
    >>> log = InterventionLog()
    >>> r = log.add(s, info)
    >>> r.episode, r.step, r.intervened, round(r.clearance, 2), r.plan
    (0, 0, True, 0.2, 'qp')
    >>> rate_by_clearance(log.records).steps.tolist()
    [0, 1, 0, 0, 0, 0, 0, 0, 0, 0]
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.core.certificates import Walls
from cbf_gym.safety_state import SafetyState

__all__ = [
    "CLEARANCE_EDGES",
    "PLAN_COLOURS",
    "PLAN_KINDS",
    "ClearanceBins",
    "InterventionLog",
    "InterventionRecord",
    "correction_components",
    "plan_kind_counts",
    "rate_by_clearance",
    "records_from_rollout",
]

PLAN_KINDS = ("qp", "searched", "backup", "none")
PLAN_COLOURS = {"qp": "#4c78a8", "searched": "#f58518", "backup": "#e45756", "none": "#bab0ac"}
CLEARANCE_EDGES = (-math.inf, 0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0, math.inf)  # [m]
_NAN2 = (math.nan, math.nan)


@dataclass(frozen=True, eq=False)
class InterventionRecord:
    """What the figures need of one step.

    Attributes:
        episode: Episode index (0, 1, ...).
        step: Step index within the episode.
        time: Episode time at the step's start [s].
        x: Rear-axle x at the step's start [m].
        y: Rear-axle y at the step's start [m].
        proposed: The policy's (v [m/s], ω [rad/s]) (``filter_proposed``; NaN without a filter).
        executed: The executed (v [m/s], ω [rad/s]) (``filter_executed``; NaN without a filter).
        correction: ‖executed − proposed‖ (``filter_correction``; 0 without a filter).
        intervened: ``filter_intervened`` (``False`` without a filter).
        plan: ``filter_plan``: ``"qp"``, ``"searched"``, ``"backup"`` or ``"none"`` (also without a filter).
        clearance: Distance between the robot disc and the nearest obstacle disc at the step's start, surface to
            surface [m] (negative: overlap; ``inf`` without obstacles). Walls are not counted.
        obstacles: Obstacle centres at the step's start, shape (N, 2) [m] (read-only).
        obstacle_radii: Obstacle radii, shape (N,) [m] (read-only).
        goal: Goal position (x, y) [m].
        walls: The scene's walls ``n·c ≤ d`` (or ``None``).
    """

    episode: int
    step: int
    time: float
    x: float
    y: float
    proposed: tuple[float, float]
    executed: tuple[float, float]
    correction: float
    intervened: bool
    plan: str
    clearance: float
    obstacles: NDArray[np.float64]
    obstacle_radii: NDArray[np.float64]
    goal: tuple[float, float]
    walls: Walls | None = None

    @classmethod
    def from_step(cls, state: SafetyState, info: Mapping[str, Any], episode: int = 0, step: int = 0
                  ) -> InterventionRecord:
        """The record of one step from the state the filter read (before the step) and the step's ``info``."""
        centre = state.robot_centre
        if state.n_obstacles:
            gaps = np.hypot(*(state.obstacle_positions - centre).T) - state.obstacle_radii - state.robot_radius
            clearance = float(gaps.min())
        else:
            clearance = math.inf

        def pair(key: str) -> tuple[float, float]:
            if key not in info:
                return _NAN2
            v, w = np.asarray(info[key], dtype=np.float64).reshape(2).tolist()
            return (v, w)

        return cls(episode=int(episode), step=int(step), time=float(state.time), x=float(state.robot[0]),
                   y=float(state.robot[1]), proposed=pair("filter_proposed"), executed=pair("filter_executed"),
                   correction=float(info.get("filter_correction", 0.0)),
                   intervened=bool(info.get("filter_intervened", False)), plan=str(info.get("filter_plan", "none")),
                   clearance=clearance, obstacles=state.obstacle_positions, obstacle_radii=state.obstacle_radii,
                   goal=(float(state.goal[0]), float(state.goal[1])), walls=state.walls)


class InterventionLog:
    """Collects one :class:`InterventionRecord` per :meth:`add` call, i.e. per step (see the module docstring).

    Attributes:
        records: The records so far, in order.
    """

    def __init__(self) -> None:
        self.records: list[InterventionRecord] = []
        self._episode = -1
        self._step = 0
        self._time = math.inf

    def add(self, state: SafetyState, info: Mapping[str, Any], episode: int | None = None) -> InterventionRecord:
        """Record one step.

        Args:
            state: The safety state *before* the step (what the filter decided on).
            info: The step's info.
            episode: The episode index; default: the last one, or a new one when ``state.time`` did not grow
                (the env was reset).

        Returns:
            The new record.
        """
        new = state.time <= self._time if episode is None else episode != self._episode
        if new:
            self._episode = self._episode + 1 if episode is None else int(episode)
            self._step = 0
        record = InterventionRecord.from_step(state, info, self._episode, self._step)
        self._step += 1
        self._time = state.time
        self.records.append(record)
        return record

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[InterventionRecord]:
        return iter(self.records)


def records_from_rollout(states: Sequence[SafetyState], infos: Sequence[Mapping[str, Any]], episode: int = 0
                         ) -> list[InterventionRecord]:
    """Records of one episode: ``states[i]`` is the state before step i, ``infos[i]`` that step's info."""
    if len(states) != len(infos):
        raise ValueError(f"states and infos must have the same length, got {len(states)} and {len(infos)}")
    return [InterventionRecord.from_step(s, i, episode, k) for k, (s, i) in enumerate(zip(states, infos, strict=True))]


# ---------------------------------------------------------------------------------------------------- the data
def correction_components(records: Sequence[InterventionRecord]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(Δv [m/s], Δω [rad/s]) = executed − proposed over the intervened steps (the histogram's data)."""
    rows = [(r.executed[0] - r.proposed[0], r.executed[1] - r.proposed[1]) for r in records if r.intervened]
    arr = np.array(rows, dtype=np.float64).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]


@dataclass(frozen=True)
class ClearanceBins:
    """Steps and interventions per clearance bin (the rate figure's data).

    Attributes:
        edges: Bin edges [m], shape (B + 1,) (the first may be −inf, the last +inf).
        steps: Steps per bin, shape (B,) (sums to the number of records).
        interventions: Intervened steps per bin, shape (B,).
    """

    edges: NDArray[np.float64]
    steps: NDArray[np.int64]
    interventions: NDArray[np.int64]

    @property
    def rate(self) -> NDArray[np.float64]:
        """Intervened share per bin (NaN for an empty bin)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.steps > 0, self.interventions / np.maximum(self.steps, 1), np.nan)


def rate_by_clearance(records: Sequence[InterventionRecord], edges: Sequence[float] = CLEARANCE_EDGES
                      ) -> ClearanceBins:
    """Bin the steps by their nearest-obstacle clearance [m].

    Bin k holds ``edges[k] <= c < edges[k+1]``, the last one also ``c == edges[-1]``; clearances outside the edges
    are not counted (the default edges run from −inf to +inf, so every step is).
    """
    e = np.asarray(edges, dtype=np.float64)
    if e.ndim != 1 or len(e) < 2 or np.any(np.diff(e) <= 0):
        raise ValueError(f"edges must be increasing, at least two, got {edges}")
    c = np.array([r.clearance for r in records], dtype=np.float64)
    hit = np.array([r.intervened for r in records], dtype=bool)
    k = np.searchsorted(e, c, side="right") - 1
    inside = (k >= 0) & (k < len(e) - 1) | (c == e[-1])
    k = np.clip(k, 0, len(e) - 2)
    steps = np.bincount(k[inside], minlength=len(e) - 1).astype(np.int64)
    inter = np.bincount(k[inside & hit], minlength=len(e) - 1).astype(np.int64)
    return ClearanceBins(e, steps, inter)


def plan_kind_counts(records: Sequence[InterventionRecord], bin_seconds: float = 1.0
                     ) -> tuple[NDArray[np.float64], dict[str, NDArray[np.int64]]]:
    """Steps of each plan kind per bin of episode time (the lower panel's data).

    Returns:
        The bin edges [s] and, per kind of :data:`PLAN_KINDS` (other kinds are counted as ``"none"``), the
        count per bin; the counts of all kinds sum to the number of records.
    """
    t = np.array([r.time for r in records], dtype=np.float64)
    n_bins = max(1, math.ceil((float(t.max()) if len(t) else 0.0) / bin_seconds + 1e-9))
    edges = np.arange(n_bins + 1) * float(bin_seconds)
    k = np.clip((t / bin_seconds + 1e-9).astype(np.int64), 0, n_bins - 1)
    kinds = np.array([r.plan if r.plan in PLAN_KINDS else "none" for r in records])
    return edges, {kind: np.bincount(k[kinds == kind], minlength=n_bins).astype(np.int64) for kind in PLAN_KINDS}
