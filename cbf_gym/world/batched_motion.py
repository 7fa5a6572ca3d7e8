"""Obstacle motion of N worlds at once: the sampled-motion rule over padded (N, M) arrays.

The batched twin of :class:`~cbf_gym.world.obstacle_set.SampledMotion` for a native vector environment.
Every world's obstacles sit in one row of complex arrays ``z = x + iy`` [m] and ``vz`` [m/s] (padding
rows hold zeros and never move). A :meth:`BatchedMotion.step` advances *all* of them by one call of the
compiled :func:`~cbf_gym.world.motion_compiled.advance_kernel`: ``z += vz·dt``, then, for the few obstacles
whose due time has come, the events and the plan of the next step with exactly the rule of
:mod:`cbf_gym.world.motion_kernels` (velocity held over each step; a step that would cross an event — a
bounce, a waypoint corner, a ping-pong reversal, the end of a stopping path — is shortened to land on it,
and the event applies at the step's end). A world here and the same scene in an
:class:`~cbf_gym.world.obstacles.ObstacleSet` agree to rounding (tested to 1e-12); the numpy form of the rule
is the tests' oracle (``tests/oracles/batched_motion.py``).

A world's row is loaded from a freshly built :class:`~cbf_gym.world.obstacles.ObstacleSet` (which has
reset and planned its first step): :meth:`BatchedMotion.load` copies its kernels' state, so the scene
reading and the reset rule (waypoint offsets, clamping into boxes) are not written twice. Static,
constant-velocity, bouncing and waypoint (loop, ping-pong, stop; :class:`~cbf_gym.world.obstacles.Segment`)
motion are compiled; :meth:`load` refuses a user-defined :class:`~cbf_gym.world.obstacles.MotionModel` with a
``TypeError``, and :meth:`load_external` takes such a set's state as rows that its own Python rule moves (the vector
env writes them back each step: slower, one set step per world).

Example:
    >>> from cbf_gym.world.obstacles import Bouncing, Obstacle, ObstacleSet
    >>> scene = [Obstacle(0.5, Bouncing((0.0, 0.0), (1.0, 0.0), (-1.0, 1.0, -1.0, 1.0), 0.5))]
    >>> motion = BatchedMotion(n_envs=2, capacity=1, dt=0.1)
    >>> for i in range(2):
    ...     motion.load(i, ObstacleSet(scene, dt=0.1))
    >>> for _ in range(5):
    ...     motion.step()
    >>> motion.z.real.round(12).tolist(), motion.vz.real.tolist()  # on the wall, reflected
    ([[0.5], [0.5]], [[-1.0], [-1.0]])
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.world.motion_compiled import BOUNCING, LOOP, PASSIVE, PINGPONG, STOP, advance_kernel
from cbf_gym.world.motion_kernels import (
    BouncingBatch,
    ConstantVelocityBatch,
    StaticBatch,
    WaypointsBatch,
)
from cbf_gym.world.obstacle_set import ObstacleSet, SampledMotion, check_period
from cbf_gym.world.obstacles import Obstacle
from cbf_gym.world.scene_random import draw_kernel

if TYPE_CHECKING:
    from cbf_gym.world.scene_random import SceneDraw

__all__ = ["BOUNCING", "LOOP", "PASSIVE", "PINGPONG", "STOP", "BatchedMotion"]

_WAYPOINT_KINDS = {"loop": LOOP, "pingpong": PINGPONG, "stop": STOP}

Index = NDArray[np.intp]
_STATE = ("z", "vz", "radii", "mask", "kind", "due", "pending", "target", "speed", "nominal", "box", "points",
          "seg_velocity", "n_points", "seg", "sign", "stopped")  # the per-obstacle arrays, (N, M, ...)


def _complex(re: NDArray[np.float64], im: NDArray[np.float64]) -> NDArray[np.complex128]:
    out = np.empty(np.shape(re), dtype=np.complex128)
    out.real, out.imag = re, im
    return out


class BatchedMotion:
    """Positions, velocities, event state and clocks of N worlds' obstacles, (N, M) padded arrays.

    Args:
        n_envs: Number of worlds N, ≥ 1.
        capacity: Obstacle rows M per world to start with (grown by :meth:`load` when a scene needs more).
        dt: Control period [s] every step uses (the period the loaded sets were planned for).

    Attributes:
        z: Positions, complex (N, M) [m] (0 on padding).
        vz: Velocities held over the coming step, complex (N, M) [m/s].
        radii: Radii (N, M) [m] (0 on padding).
        mask: Which rows are real obstacles, bool (N, M).
        clock: Time since each world's reset [s], (N,).
    """

    def __init__(self, n_envs: int, capacity: int, dt: float) -> None:
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
        self.n_envs = int(n_envs)
        self.dt = check_period(dt)
        self.clock = np.zeros(self.n_envs)
        self._allocate(max(0, int(capacity)), 2)

    # ------------------------------------------------------------------ storage
    def _allocate(self, m: int, p: int) -> None:
        n = self.n_envs
        self.m, self.p = m, p
        self.z = np.zeros((n, m), dtype=np.complex128)
        self.vz = np.zeros((n, m), dtype=np.complex128)
        self.radii = np.zeros((n, m))
        self.mask = np.zeros((n, m), dtype=bool)
        self.kind = np.zeros((n, m), dtype=np.int8)
        self.due = np.full((n, m), math.inf)  # [s] clock from which an obstacle needs an update
        self.pending = np.zeros((n, m), dtype=bool)  # its coming step ends on its event point
        self.target = np.zeros((n, m), dtype=np.complex128)  # [m] that event point
        self.speed = np.zeros((n, m))  # [m/s] nominal speed
        self.nominal = np.zeros((n, m), dtype=np.complex128)  # [m/s] a bouncing disc's direction of travel
        self.box = np.zeros((n, m, 4))  # [m] a bouncing centre's box (x_lo, x_hi, y_lo, y_hi)
        self.points = np.zeros((n, m, p), dtype=np.complex128)  # [m] a path's points (a loop closed)
        self.seg_velocity = np.zeros((n, m, p - 1), dtype=np.complex128)  # [m/s] along each segment
        self.n_points = np.full((n, m), 2, dtype=np.intp)
        self.seg = np.zeros((n, m), dtype=np.intp)  # current segment
        self.sign = np.ones((n, m), dtype=np.intp)  # +1 forward along it, −1 backward (ping-pong)
        self.stopped = np.zeros((n, m), dtype=bool)
        self._make_views()

    def _grow(self, m: int, p: int) -> None:
        """Reallocate to at least M = ``m`` rows and ``p`` path points, keeping every world's state."""
        old = {name: getattr(self, name) for name in _STATE}
        om, op = self.m, self.p
        self._allocate(max(m, om), max(p, op))
        for name, arr in old.items():
            new = getattr(self, name)
            if arr.ndim == 2:
                new[:, :om] = arr
            else:
                new[:, :om, :arr.shape[2]] = arr

    # ------------------------------------------------------------------ reset
    def load(self, i: int, obstacles: ObstacleSet) -> None:
        """Make world ``i`` the state of ``obstacles`` (a set just built or reset: clock 0, first step planned).

        Raises:
            TypeError: A user-defined motion model (no batched kernel).
            ValueError: The set is planned for another period than ``dt``.
        """
        self._load(np.array([i], dtype=np.intp), [len(obstacles)], obstacles)

    def load_external(self, i: int, obstacles: ObstacleSet) -> None:
        """Make world ``i`` the positions, velocities and radii of ``obstacles``, moved by the set itself.

        The rows are passive here (never due): after each :meth:`step` their owner overwrites them with the set's
        own step (:meth:`write_external`) — the path for user-defined motion models, which have no kernel.
        """
        if obstacles.dt != self.dt or obstacles.time != 0.0:
            raise ValueError(f"the set must be freshly reset and planned for dt={self.dt}, got dt {obstacles.dt} "
                             f"at time {obstacles.time}")
        n = len(obstacles)
        if n > self.m:
            self._grow(n, self.p)
        self._clear(i)
        self.clock[i] = 0.0
        self.write_external(i, obstacles)
        self.radii[i, :n] = obstacles.radii
        self.mask[i, :n] = True

    def write_external(self, i: int, obstacles: ObstacleSet) -> None:
        """World ``i``'s rows take the set's current positions and velocities (see :meth:`load_external`)."""
        n = len(obstacles)
        self.z[i, :n], self.vz[i, :n] = obstacles.z, obstacles.vz

    def load_scenes(self, rows: Index, scenes: Sequence[Sequence[Obstacle]]) -> None:
        """Start worlds ``rows`` on the obstacles of ``scenes`` (one per row), at t = 0, first step planned.

        All of them go through one :class:`~cbf_gym.world.obstacles.ObstacleSet` (its reset and plan are
        per obstacle, so sharing a set changes no value) and are written with one fancy assignment per field.

        Raises:
            TypeError: A user-defined motion model (no batched kernel).
        """
        counts = [len(obstacles) for obstacles in scenes]
        self._load(np.asarray(rows, dtype=np.intp), counts,
                   ObstacleSet([o for obstacles in scenes for o in obstacles], dt=self.dt))

    def load_draws(self, rows: Index, draws: Sequence[SceneDraw]) -> None:
        """Start worlds ``rows`` on the random scenes ``draws`` (one per row, of one config), at t = 0.

        The same state as :meth:`load_scenes` of ``[d.scenario().obstacles for d in draws]``, value for value:
        the kernels are built straight from the drawn arguments (as the models' ``make_batch`` would build
        them, one kernel for all rows), without building and reading back one model object per obstacle.
        """
        counts = [len(d.radii) for d in draws]
        total = int(sum(counts))
        radii = np.array([r for d in draws for r in d.radii], dtype=np.float64)
        batches = [draw_kernel(draws, total)] if total else []
        self._load(np.asarray(rows, dtype=np.intp), counts, SampledMotion(batches, total, self.dt), radii)

    def _load(self, rows: Index, counts: Sequence[int], obstacles: ObstacleSet | SampledMotion,
              radii: NDArray[np.float64] | None = None) -> None:
        """Worlds ``rows`` take ``counts`` consecutive obstacles each of the freshly planned set ``obstacles``.

        ``obstacles`` is an :class:`ObstacleSet`, or its engine with the ``radii`` of its obstacles.
        """
        if isinstance(obstacles, ObstacleSet):
            motion, radii = obstacles._motion, obstacles.radii
        else:
            motion = obstacles
        if motion.period != self.dt or motion.clock != 0.0:
            raise ValueError(f"the set must be freshly reset and planned for dt={self.dt}, got period "
                             f"{motion.period} at clock {motion.clock}")
        paths = [b for b in motion.batches if isinstance(b, WaypointsBatch)]
        p = max((len(pts) for b in paths for pts in b.pts), default=2)
        if max(counts, default=0) > self.m or p > self.p:
            self._grow(max(counts, default=0), p)
        self._clear(rows)
        self.clock[rows] = 0.0
        total = int(sum(counts))
        if not total:
            return
        starts = np.cumsum([0, *counts[:-1]])
        dest = np.repeat(rows * self.m - starts, counts) + np.arange(total)  # flat index of each set obstacle
        self._f_z[dest], self._f_vz[dest] = motion.z, motion.vz
        self._f_radii[dest] = radii
        self._f_mask[dest] = True
        for b in motion.batches:
            if isinstance(b, (StaticBatch, ConstantVelocityBatch)):
                continue
            if not isinstance(b, (BouncingBatch, WaypointsBatch)):
                raise TypeError(f"{type(b).__name__} motion has no compiled kernel: load such a set with "
                                "load_external (the vector env does, for fixed scenes with user-defined models)")
            f = dest[b.where]
            self._f_due[f], self._f_pending[f], self._f_target[f] = b.due, b.pending, b.target
            self._f_speed[f] = b.speed
            if isinstance(b, BouncingBatch):
                self._f_kind[f] = BOUNCING
                self._f_nominal[f] = b.v
                self._f_box[f] = b.box
                continue
            self._f_kind[f] = _WAYPOINT_KINDS[b.mode]
            self._f_seg[f], self._f_sign[f], self._f_stopped[f] = b.k, b.sign, b.stopped
            sizes = [len(pts) for pts in b.pts]
            self._f_n_points[f] = sizes
            if min(sizes) == max(sizes):  # paths of one length (every random scene's): one assignment each
                self._f_points[f, :sizes[0]] = b.pts
                self._f_seg_velocity[f, :sizes[0] - 1] = b.vel
                continue
            for j, (pts, vel) in enumerate(zip(b.pts, b.vel, strict=True)):
                self._f_points[f[j], :len(pts)] = pts
                self._f_seg_velocity[f[j], :len(vel)] = vel

    def copy_rows(self, rows: Index, src: BatchedMotion, j: int) -> None:
        """Make worlds ``rows`` copies of world ``j`` of ``src`` (a fixed scene's reset state, loaded once)."""
        if src.m > self.m or src.p > self.p:
            self._grow(src.m, src.p)
        self._clear(rows)
        m, p = src.m, src.p
        for name in _STATE:
            value = getattr(src, name)[j]
            target = getattr(self, name)
            if value.ndim == 1:
                target[rows, :m] = value
            else:
                target[rows, :m, :value.shape[1]] = value
        self.clock[rows] = 0.0
        assert p <= self.p

    def copy_same_rows(self, rows: Index, src: BatchedMotion) -> None:
        """Make worlds ``rows`` copies of the same worlds of ``src`` (every field; ``src`` of the same N)."""
        if src.m > self.m or src.p > self.p:
            self._grow(src.m, src.p)
        m, p = src.m, src.p
        if (m, p) == (self.m, self.p):  # the usual case: whole rows, a single one as plain views
            index: int | Index = int(rows[0]) if len(rows) == 1 else rows
            for name in _STATE:
                getattr(self, name)[index] = getattr(src, name)[index]
            self.clock[index] = src.clock[index]
            return
        self._clear(rows)  # the columns beyond src's become padding
        for name in _STATE:
            value = getattr(src, name)[rows]
            target = getattr(self, name)
            if value.ndim == 2:
                target[rows, :m] = value
            else:
                target[rows, :m, :value.shape[2]] = value
        self.clock[rows] = src.clock[rows]

    def _clear(self, rows: int | Index) -> None:
        """Rows back to padding: no obstacle, passive, never due.

        The kind-specific fields (boxes, paths, segments) are left as they are: they are read only for
        obstacles of their kind, and loading one writes all of its own.
        """
        for arr, value in ((self.z, 0.0), (self.vz, 0.0), (self.radii, 0.0), (self.mask, False),
                           (self.kind, PASSIVE), (self.due, math.inf), (self.pending, False)):
            arr[rows] = value

    # ------------------------------------------------------------------ stepping
    def _make_views(self) -> None:
        """Flat (N·M, ...) views of the per-obstacle arrays: the event pass indexes them with one flat index."""
        n_rows = self.n_envs * self.m
        for name in _STATE:
            arr = getattr(self, name)
            setattr(self, "_f_" + name, arr.reshape((n_rows, *arr.shape[2:])))

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_f_")}  # views: rebuilt, not copied

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._make_views()

    def step(self) -> None:
        """Advance every world by ``dt``: straight lines at the held velocities, then the due events.

        One call of the compiled :func:`~cbf_gym.world.motion_compiled.advance_kernel` on these arrays.
        """
        advance_kernel(self.z, self.vz, self.clock, self.dt, self.kind, self.due, self.pending, self.target,
                       self.speed, self.nominal, self.box, self.points, self.seg_velocity, self.n_points, self.seg,
                       self.sign, self.stopped)
