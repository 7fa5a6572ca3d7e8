"""How each motion kind enters the compiled motion state (private): one loader per kind, built by the models.

The models of :mod:`cbf_gym.world.obstacles` build one :class:`Batch` per kind and set
(:meth:`~cbf_gym.world.obstacles.MotionModel.make_batch`); a batch reads its models' parameters once and, at every
reset, writes their state at t = 0 into a :class:`~cbf_gym.world.motion_rows.MotionRows` row: positions and
velocities, the kind, and what the compiled rule (:mod:`cbf_gym.world.motion_compiled`) needs — nominal speeds,
a bouncing centre's box, a path's points, segment velocities and where along it the obstacle starts. The rule
itself — velocity held over each step, events landing exactly on step ends — runs only in the kernels (its scalar
numpy form is the tests' oracle, ``tests/oracles/sampled_motion.py``). A user-defined model is a
:class:`GenericBatch`: stepped by its own ``step`` every step, in Python, its rows passive to the kernels.
"""

from __future__ import annotations

import bisect
import itertools
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from cbf_gym.world.motion_compiled import BOUNCING, LOOP, PASSIVE, PINGPONG, STOP

if TYPE_CHECKING:
    from cbf_gym.world.motion_rows import MotionRows
    from cbf_gym.world.protocols import SteppedModel

__all__ = ["Batch", "BouncingBatch", "ConstantVelocityBatch", "GenericBatch", "StaticBatch", "WaypointsBatch"]

Index = slice | NDArray[np.intp]
Complex = NDArray[np.complex128]

_MODES = {"loop": LOOP, "pingpong": PINGPONG, "stop": STOP}


class Batch(ABC):
    """Obstacles of one motion kind at ``index`` of a set (a slice or an index array).

    Attributes:
        index: As given.
        points: The longest path of the batch [points] (2 for kinds without paths).
    """

    points = 2

    def __init__(self, index: Index) -> None:
        self.index = index

    @abstractmethod
    def reset(self, rows: MotionRows) -> None:
        """Write the state at t = 0 into row 0 of ``rows``, at :attr:`index` (its first step not yet planned)."""


class StaticBatch(Batch):
    """Obstacles that never move, at ``z0`` (G,) [m]."""

    def __init__(self, z0: Complex, index: Index) -> None:
        super().__init__(index)
        self.z0 = z0

    def reset(self, rows: MotionRows) -> None:
        """Positions ``z0``, velocities 0, passive."""
        rows.z[0, self.index], rows.vz[0, self.index], rows.kind[0, self.index] = self.z0, 0.0, PASSIVE


class ConstantVelocityBatch(Batch):
    """Straight lines forever from ``z0`` (G,) [m] at ``v0`` (G,) [m/s] (no events)."""

    def __init__(self, z0: Complex, v0: Complex, index: Index) -> None:
        super().__init__(index)
        self.z0, self.v0 = z0, v0

    def reset(self, rows: MotionRows) -> None:
        """Initial positions and the constant velocities, passive."""
        rows.z[0, self.index], rows.vz[0, self.index], rows.kind[0, self.index] = self.z0, self.v0, PASSIVE


class BouncingBatch(Batch):
    """Constant speed inside per-obstacle boxes, reflected specularly by the walls.

    The event is the disc touching a wall (its centre reaching the box shrunk by the radius); at a corner both
    components reflect at once.

    Args:
        z0: Initial positions (G,) [m] (clamped into the boxes).
        v0: Initial velocities (G,) [m/s].
        lo: Lowest allowed centre (x, y) per obstacle, (G, 2) [m] (the arena shrunk by the radius).
        hi: Highest allowed centre, (G, 2) [m].
        index: Their place in the set.
    """

    def __init__(self, z0: Complex, v0: Complex, lo: NDArray[np.float64], hi: NDArray[np.float64],
                 index: Index) -> None:
        super().__init__(index)
        self.lo, self.hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        x0 = np.clip(z0.real, self.lo[:, 0], self.hi[:, 0])
        y0 = np.clip(z0.imag, self.lo[:, 1], self.hi[:, 1])
        self.z0 = (x0 + 1j * y0).astype(np.complex128)
        self.v0 = np.asarray(v0, dtype=np.complex128)
        self.box = np.stack((self.lo[:, 0], self.hi[:, 0], self.lo[:, 1], self.hi[:, 1]), axis=1)

    def reset(self, rows: MotionRows) -> None:
        """Initial positions and velocities, their boxes and speeds."""
        i = self.index
        rows.z[0, i], rows.vz[0, i], rows.nominal[0, i] = self.z0, self.v0, self.v0
        rows.kind[0, i], rows.speed[0, i], rows.box[0, i] = BOUNCING, np.abs(self.v0), self.box


class WaypointsBatch(Batch):
    """Constant speed along polylines, all in one mode; corners, reversals and the end are the events.

    Modes: ``"loop"`` (the closing leg is part of the path), ``"pingpong"`` (retrace backwards) and ``"stop"`` (halt
    at the last point). At every event an obstacle is put exactly on the waypoint, so it never drifts off its path.

    Args:
        points: Per path, its points (K_g, 2) [m] (a loop already closed).
        cums: Per path, the arc length at each point (K_g,) [m].
        speeds: Per path, the speed [m/s].
        offsets: Arc length already travelled along the (looped or ping-ponged) path at t = 0, (G,) [m].
        mode: ``"loop"``, ``"pingpong"`` or ``"stop"``.
        index: Their place in the set.
    """

    def __init__(self, points: Sequence[NDArray[np.float64]], cums: Sequence[NDArray[np.float64]],
                 speeds: Sequence[float], offsets: Sequence[float], mode: str, index: Index) -> None:
        super().__init__(index)
        if mode not in _MODES:
            raise ValueError(f"unknown waypoint mode {mode!r}")
        self.mode, self.points_xy, self.cums = mode, list(points), list(cums)
        self.speeds, self.offsets = [float(s) for s in speeds], [float(o) for o in offsets]
        self.pts = [[complex(x, y) for x, y in np.asarray(p, dtype=np.float64).tolist()] for p in points]
        self.cum = [np.asarray(c, dtype=np.float64).tolist() for c in cums]
        # [m/s] velocity along each segment
        self.vel = [[s * (b - a) / abs(b - a) for a, b in itertools.pairwise(p)]
                    for p, s in zip(self.pts, self.speeds, strict=True)]
        self.points = max(len(p) for p in self.pts)
        self.starts = [self._start(j) for j in range(len(self.pts))]
        # what reset writes, as arrays (one assignment per field): the start state, then the padded paths
        k, sign, stopped, z, vz = (list(col) for col in zip(*self.starts, strict=True))
        self._seg, self._sign = np.array(k, dtype=np.intp), np.array(sign, dtype=np.intp)
        self._stopped, self._z, self._vz = np.array(stopped), np.array(z), np.array(vz)
        self._speed, self._n = np.array(self.speeds), np.array([len(p) for p in self.pts], dtype=np.intp)
        self._pts = np.zeros((len(self.pts), self.points), dtype=np.complex128)
        self._vel = np.zeros((len(self.pts), self.points - 1), dtype=np.complex128)
        for j, (p, v) in enumerate(zip(self.pts, self.vel, strict=True)):
            self._pts[j, :len(p)], self._vel[j, :len(v)] = p, v

    def _start(self, j: int) -> tuple[int, int, bool, complex, complex]:
        """Obstacle ``j`` at t = 0: ``(segment, sign, stopped, position [m], velocity [m/s])``, ``offset`` along."""
        s, pts, cum = self.offsets[j], self.pts[j], self.cum[j]
        n, total = len(pts) - 1, cum[-1]
        sign, stopped = 1, False
        if self.mode == "stop":
            d, stopped = min(s, total), s >= total
        elif self.mode == "loop":
            d = s % total
        else:
            period = s % (2.0 * total)
            d, sign = (2.0 * total - period, -1) if period > total else (period, 1)
        # At a waypoint, the segment it leaves along (forward: the next one, backward: the previous).
        k = bisect.bisect_right(cum, d) - 1 if sign > 0 else bisect.bisect_left(cum, d) - 1
        k = min(max(k, 0), n - 1)
        z = pts[n] if stopped else pts[k] + (d - cum[k]) / (cum[k + 1] - cum[k]) * (pts[k + 1] - pts[k])
        return k, sign, stopped, z, 0j if stopped else sign * self.vel[j][k]

    def reset(self, rows: MotionRows) -> None:
        """Every obstacle ``offset`` along its path, on the segment it moves along; the paths themselves."""
        i, p = self.index, self.points
        rows.z[0, i], rows.vz[0, i], rows.speed[0, i] = self._z, self._vz, self._speed
        rows.kind[0, i] = _MODES[self.mode]
        rows.seg[0, i], rows.sign[0, i], rows.stopped[0, i], rows.n_points[0, i] = (self._seg, self._sign,
                                                                                    self._stopped, self._n)
        rows.points[0, i, :p], rows.seg_velocity[0, i, :p - 1] = self._pts, self._vel


class GenericBatch(Batch):
    """User-defined models, stepped one by one through their own ``step`` (every step), passive to the kernels.

    Such a model should hold its velocity over each step, as the built-in ones do, for the safety filter's ∂h/∂t to
    be exact; nothing here enforces it.

    Args:
        models: The models (the set's private copies).
        index: Their place in the set.
    """

    def __init__(self, models: Sequence[SteppedModel], index: Index) -> None:
        super().__init__(index)
        self.models = list(models)
        self.where = list(range(index.start or 0, index.stop)) if isinstance(index, slice) else [int(i) for i in index]

    def _write(self, rows: MotionRows) -> None:
        for i, m in zip(self.where, self.models, strict=True):
            rows.z[0, i] = complex(m._p[0], m._p[1])
            rows.vz[0, i] = complex(m._v[0], m._v[1])

    def reset(self, rows: MotionRows) -> None:
        """Reset every model."""
        for m in self.models:
            m.reset()
        self._write(rows)
        rows.kind[0, self.index] = PASSIVE

    def update(self, rows: MotionRows, dt: float) -> None:
        """Step every model by ``dt`` [s] and write their states."""
        for m in self.models:
            m.step(dt)
        self._write(rows)
