"""The compiled motion state of N worlds' obstacles: padded (N, M) arrays, stepped by :mod:`motion_compiled`.

:class:`MotionRows` holds every per-obstacle field of the sampled-motion rule (positions, held velocities, kinds,
due times, event points, boxes, paths) for N worlds and steps them with one kernel call. The single env's
:class:`~cbf_gym.world.obstacle_set.ObstacleSet` is N = 1 of it; the native vector env's
:class:`~cbf_gym.world.batched_motion.BatchedMotion` adds the loading of worlds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.world.motion_compiled import ADVANCE, EVENTS, PASSIVE, PLAN, motion_kernel

__all__ = ["STATE", "MotionRows", "check_period"]

Index = NDArray[np.intp]
STATE = ("z", "vz", "radii", "mask", "kind", "due", "pending", "target", "speed", "nominal", "box", "points",
         "seg_velocity", "n_points", "seg", "sign", "stopped")  # the per-obstacle arrays, (N, M, ...)


def check_period(dt: float) -> float:
    """``dt`` [s] as a float, validated (finite and > 0).

    Raises:
        ValueError: Otherwise.
    """
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and > 0, got {dt!r}")
    return dt


class MotionRows:
    """Positions, velocities, event state and clocks of N worlds' obstacles, (N, M) padded arrays.

    Args:
        n_envs: Number of worlds N, ≥ 1.
        capacity: Obstacle rows M per world to start with (grown when a scene needs more).
        dt: Control period [s] every step uses.
        points: Path points P per obstacle to start with (≥ 2).

    Attributes:
        z: Positions, complex (N, M) [m] (0 on padding).
        vz: Velocities held over the coming step, complex (N, M) [m/s].
        radii: Radii (N, M) [m] (0 on padding).
        mask: Which rows are real obstacles, bool (N, M).
        clock: Time since each world's reset [s], (N,).
    """

    def __init__(self, n_envs: int, capacity: int, dt: float, points: int = 2) -> None:
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}")
        self.n_envs = int(n_envs)
        self.dt = check_period(dt)
        self.clock = np.zeros(self.n_envs)
        self._allocate(max(0, int(capacity)), max(2, int(points)))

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
        old = {name: getattr(self, name) for name in STATE}
        om, op = self.m, self.p
        self._allocate(max(m, om), max(p, op))
        for name, arr in old.items():
            new = getattr(self, name)
            if arr.ndim == 2:
                new[:, :om] = arr
            else:
                new[:, :om, :arr.shape[2]] = arr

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
        for name in STATE:
            arr = getattr(self, name)
            setattr(self, "_f_" + name, arr.reshape((n_rows, *arr.shape[2:])))

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_f_")}  # views: rebuilt, not copied

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._make_views()

    def step(self) -> None:
        """Advance every world by ``dt``: straight lines at the held velocities, then the due events.

        One call of the compiled :func:`~cbf_gym.world.motion_compiled.motion_kernel` on these arrays.
        """
        motion_kernel(ADVANCE, self.z, self.vz, self.clock, self.dt, *self._kernel_args())

    def _kernel_args(self) -> tuple[Any, ...]:
        return (self.kind, self.due, self.pending, self.target, self.speed, self.nominal, self.box, self.points,
                self.seg_velocity, self.n_points, self.seg, self.sign, self.stopped)

    def plan(self, dt: float) -> float:
        """Plan every event obstacle's coming step of ``dt`` [s] from its state now; the earliest due time [s]."""
        return motion_kernel(PLAN, self.z, self.vz, self.clock, dt, *self._kernel_args())

    def events(self, dt: float) -> float:
        """The due obstacles' events at the current clocks (positions already advanced); the next due time [s]."""
        return motion_kernel(EVENTS, self.z, self.vz, self.clock, dt, *self._kernel_args())
