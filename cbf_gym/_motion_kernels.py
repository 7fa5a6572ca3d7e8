"""Vectorised kernels behind :mod:`cbf_gym.obstacles` (private).

A kernel advances every obstacle of one motion kind at once. Positions and velocities are complex
numbers ``x + iy`` in two arrays owned by the caller (an :class:`~cbf_gym.obstacles.ObstacleSet`, or
a single model's arrays of length one); each kernel reads and writes its obstacles at ``index`` (a
slice when they are contiguous, else an index array). All constants are precomputed at
construction. Between events (bounces, corners) obstacles move on straight lines, which the caller
advances with one ``z += vz·dt`` for the whole set; a kernel does its exact (heavier) update only at
its events.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from cbf_gym.obstacles import MotionModel

__all__ = [
    "EVENT_GUARD",
    "Batch",
    "BouncingBatch",
    "ConstantVelocityBatch",
    "GenericBatch",
    "PathTables",
    "StaticBatch",
    "WaypointsBatch",
    "path_tables",
]

Index = slice | NDArray[np.intp]
Complex = NDArray[np.complex128]

_PROBE = 1e-9  # [m] look-ahead along the path that picks the segment a velocity belongs to
EVENT_GUARD = 1e-9  # [s] a step ending this close before an event already takes the exact update


class Batch(ABC):
    """Obstacles of one motion kind, stepped together.

    Between *events* (a bounce, a waypoint corner, an arrival) every obstacle moves in a straight
    line at constant velocity, so the caller advances them with ``z += vz·dt`` alone; only a step
    that reaches :attr:`t_next` calls :meth:`event`, which recomputes the state exactly.

    Args:
        index: Where the obstacles sit in the caller's arrays.

    Attributes:
        t_next: Time of the next event [s] (``inf`` when none, ``-inf`` to be called every step).
    """

    def __init__(self, index: Index) -> None:
        self.index = index
        self.t_next = math.inf

    @abstractmethod
    def reset(self, z: Complex, vz: Complex) -> None:
        """Write the state at t = 0 (positions [m], velocities [m/s]) and set :attr:`t_next`."""

    def linear(self, z: Complex, vz: Complex, dt: float) -> None:
        """Advance by ``dt`` [s] on straight lines (no event inside the step)."""
        i = self.index
        z[i] = z[i] + vz[i] * dt

    def event(self, z: Complex, vz: Complex, clock: float, dt: float) -> None:
        """Bring the obstacles exactly to time ``clock`` [s], the end of a step of ``dt`` [s]."""
        self.linear(z, vz, dt)


class StaticBatch(Batch):
    """Obstacles that never move.

    Args:
        z0: Positions (G,) [m].
        index: Their place in the caller's arrays.
    """

    def __init__(self, z0: Complex, index: Index) -> None:
        super().__init__(index)
        self.z0 = z0

    def reset(self, z: Complex, vz: Complex) -> None:
        """Positions to ``z0``, velocities to zero."""
        z[self.index] = self.z0
        vz[self.index] = 0.0

    def linear(self, z: Complex, vz: Complex, dt: float) -> None:
        """Nothing moves."""


class ConstantVelocityBatch(Batch):
    """Straight lines forever (no events).

    Args:
        z0: Initial positions (G,) [m].
        v0: Velocities (G,) [m/s].
        index: Their place in the caller's arrays.
    """

    def __init__(self, z0: Complex, v0: Complex, index: Index) -> None:
        super().__init__(index)
        self.z0, self.v0 = z0, v0

    def reset(self, z: Complex, vz: Complex) -> None:
        """Initial positions and the constant velocities."""
        z[self.index] = self.z0
        vz[self.index] = self.v0


class BouncingBatch(Batch):
    """Constant speed inside per-obstacle boxes, folded back specularly (any number of bounces).

    Args:
        z0: Initial positions (G,) [m].
        v0: Initial velocities (G,) [m/s].
        lo: Lowest allowed centre (x, y) per obstacle, (G, 2) [m] (the arena shrunk by the radius).
        hi: Highest allowed centre, (G, 2) [m].
        index: Their place in the caller's arrays.
    """

    def __init__(self, z0: Complex, v0: Complex, lo: NDArray[np.float64], hi: NDArray[np.float64],
                 index: Index) -> None:
        super().__init__(index)
        self.z0, self.v0 = z0, v0
        self.lo = np.ascontiguousarray(lo, dtype=np.float64)
        self.hi = np.ascontiguousarray(hi, dtype=np.float64)
        self.span = self.hi - self.lo
        self.two_span = 2.0 * self.span

    def reset(self, z: Complex, vz: Complex) -> None:
        """Initial positions and velocities."""
        z[self.index] = self.z0
        vz[self.index] = self.v0
        self._schedule(z, vz, 0.0)

    def _schedule(self, z: Complex, vz: Complex, clock: float) -> None:
        p = z[self.index].view(np.float64).reshape(-1, 2)
        v = vz[self.index].view(np.float64).reshape(-1, 2)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            to_wall = np.where(v > 0, (self.hi - p) / v, np.where(v < 0, (self.lo - p) / v, np.inf))
        self.t_next = clock + float(to_wall.min()) if to_wall.size else math.inf

    def event(self, z: Complex, vz: Complex, clock: float, dt: float) -> None:
        """Move, then fold every coordinate back into its box; a fold flips that velocity."""
        i = self.index
        p = z[i].view(np.float64).reshape(-1, 2)
        v = vz[i].view(np.float64).reshape(-1, 2)
        raw = p - self.lo + v * dt
        period = np.mod(raw, self.two_span)
        reflected = period > self.span
        p_new = self.lo + np.where(reflected, self.two_span - period, period)
        v_new = np.where(reflected, -v, v)
        z[i] = p_new.view(np.complex128).reshape(-1)
        vz[i] = v_new.view(np.complex128).reshape(-1)
        self._schedule(z, vz, clock)


@dataclass(frozen=True)
class PathTables:
    """Per-segment tables of G polylines padded to S segments (row g, column k = segment k).

    Attributes:
        inner: Arc length at the interior breakpoints, (G, S−1) [m]; padding is +inf.
        start: Segment start points, (G, S) complex [m].
        seg: Segment vectors end − start, (G, S) complex [m].
        cum: Arc length at each segment start, (G, S) [m].
        den: Arc length of each segment, (G, S) [m] (padding 1).
        vel: Velocity along each segment, (G, S) complex [m/s].
        total: Path length, (G,) [m].
        speed: (G,) [m/s].
    """

    inner: NDArray[np.float64]
    start: Complex
    seg: Complex
    cum: NDArray[np.float64]
    den: NDArray[np.float64]
    vel: Complex
    total: NDArray[np.float64]
    speed: NDArray[np.float64]


def path_tables(points: Sequence[NDArray[np.float64]], cums: Sequence[NDArray[np.float64]],
                speeds: Sequence[float]) -> PathTables:
    """Build the padded tables of several polylines.

    Args:
        points: Per path, its points (K_g, 2) [m] (a loop already closed).
        cums: Per path, the arc length at each point (K_g,) [m].
        speeds: Per path, the speed [m/s].

    Returns:
        The tables.
    """
    g, s = len(points), max(len(p) - 1 for p in points)
    inner = np.full((g, max(s - 1, 0)), np.inf)
    start = np.zeros((g, s), dtype=np.complex128)
    seg = np.zeros((g, s), dtype=np.complex128)
    vel = np.zeros((g, s), dtype=np.complex128)
    cum = np.zeros((g, s))
    den = np.ones((g, s))
    for row, (pts, c, speed) in enumerate(zip(points, cums, speeds, strict=True)):
        k = len(pts) - 1
        inner[row, : k - 1] = c[1:-1]
        d = pts[1:] - pts[:-1]
        length = np.hypot(d[:, 0], d[:, 1])
        start[row, :k] = pts[:-1, 0] + 1j * pts[:-1, 1]
        seg[row, :k] = d[:, 0] + 1j * d[:, 1]
        vel[row, :k] = speed * d[:, 0] / length + 1j * (speed * d[:, 1] / length)
        cum[row, :k] = c[:-1]
        den[row, :k] = c[1:] - c[:-1]
    total = np.array([c[-1] for c in cums], dtype=np.float64)
    return PathTables(inner, start, seg, cum, den, vel, total, np.asarray(speeds, dtype=np.float64))


class WaypointsBatch(Batch):
    """Constant speed along polylines, all in one mode; corners and arrivals are the events.

    Modes: ``"loop"`` (the closing leg is part of the path), ``"pingpong"`` (retrace backwards) and
    ``"stop"`` (halt at the last point). At an event the arc length travelled is
    ``offset + speed·clock``, so positions never drift from the path.

    Args:
        tables: The paths' tables.
        offsets: Arc length already travelled at t = 0, (G,) [m].
        mode: ``"loop"``, ``"pingpong"`` or ``"stop"``.
        index: Their place in the caller's arrays.
    """

    def __init__(self, tables: PathTables, offsets: NDArray[np.float64], mode: str, index: Index) -> None:
        super().__init__(index)
        if mode not in ("loop", "pingpong", "stop"):
            raise ValueError(f"unknown waypoint mode {mode!r}")
        self.t = tables
        self.mode = mode
        self.offsets = np.asarray(offsets, dtype=np.float64)
        self.rows = np.arange(tables.total.shape[0])
        self.two_total = 2.0 * tables.total
        self.seg_end = tables.cum + tables.den  # [m] arc length at each segment's end
        self.single = tables.start.shape[1] == 1

    def reset(self, z: Complex, vz: Complex) -> None:
        """Back to the offsets along the paths."""
        self.event(z, vz, 0.0, 0.0)

    def _coordinate(self, s: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """Distance along the polyline and direction sign (None: all forward)."""
        t = self.t
        if self.mode == "loop":
            return s % t.total, None
        if self.mode == "stop":
            return np.minimum(s, t.total), None
        period = s % self.two_total
        back = period > t.total
        return np.where(back, self.two_total - period, period), np.where(back, -1.0, 1.0)

    def event(self, z: Complex, vz: Complex, clock: float, dt: float) -> None:
        """Evaluate every path at arc length ``offset + speed·clock`` and schedule the next corner."""
        t = self.t
        s = self.offsets + t.speed * clock
        d, sign = self._coordinate(s)
        if self.single:  # one segment per path: no corner to look up
            start, cum, den, seg, vel, end = t.start[:, 0], t.cum[:, 0], t.den[:, 0], t.seg[:, 0], \
                t.vel[:, 0], self.seg_end[:, 0]
            cum_v, end_v = cum, end
        else:
            r = self.rows
            k = (t.inner <= d[:, None]).sum(1)
            start, cum, den, seg = t.start[r, k], t.cum[r, k], t.den[r, k], t.seg[r, k]
            probe = d + _PROBE if sign is None else d + _PROBE * sign
            kv = (t.inner <= probe[:, None]).sum(1)
            vel, cum_v, end_v = t.vel[r, kv], t.cum[r, kv], self.seg_end[r, kv]
        z[self.index] = start + (d - cum) / den * seg
        if sign is None:
            left = end_v - d
        else:
            vel = vel * sign
            left = np.where(sign > 0, end_v - d, d - cum_v)
        if self.mode == "stop":
            arrived = s >= t.total
            vel = np.where(arrived, 0.0, vel)
            left = np.where(arrived, np.inf, left)
        vz[self.index] = vel
        self.t_next = clock + float((left / t.speed).min())


class GenericBatch(Batch):
    """User-defined models, stepped one by one through their own ``step``.

    Args:
        models: The models (the set's private copies).
        index: Their place in the caller's arrays.
    """

    def __init__(self, models: Sequence[MotionModel], index: Index) -> None:
        super().__init__(index)
        self.t_next = -math.inf
        self.models = list(models)
        self.where = np.arange(index.start, index.stop) if isinstance(index, slice) else index

    def _write(self, z: Complex, vz: Complex) -> None:
        for i, m in zip(self.where, self.models, strict=True):
            z[i] = complex(m._p[0], m._p[1])
            vz[i] = complex(m._v[0], m._v[1])

    def reset(self, z: Complex, vz: Complex) -> None:
        """Reset every model."""
        for m in self.models:
            m.reset()
        self._write(z, vz)

    def event(self, z: Complex, vz: Complex, clock: float, dt: float) -> None:
        """Step every model by ``dt`` [s]."""
        for m in self.models:
            m.step(dt)
        self._write(z, vz)
