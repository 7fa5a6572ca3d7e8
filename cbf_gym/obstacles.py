"""Motion models of circular obstacles, pure numpy.

Each model moves one obstacle centre and reports its position [m] and velocity [m/s]; the velocity is
what the time-varying CBF's ∂h/∂t uses. Models are deterministic given their construction; random
scenes draw their parameters from the environment's ``np_random`` (see :mod:`cbf_gym.scenarios`).

* :class:`Static` — never moves.
* :class:`ConstantVelocity` — straight line forever.
* :class:`Segment` — from a start to an end point at constant speed, then stops (the paper's dynamic
  scenario).
* :class:`Waypoints` — along a polyline at constant speed, looping or ping-ponging.
* :class:`Bouncing` — constant speed, reflected by the walls of a rectangular arena.
"""

from __future__ import annotations

import copy
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cbf_gym.params import as_vector

__all__ = [
    "Bouncing",
    "ConstantVelocity",
    "MotionModel",
    "Obstacle",
    "ObstacleSet",
    "Segment",
    "Static",
    "Waypoints",
]


class MotionModel(ABC):
    """Motion of one obstacle centre."""

    def __init__(self, position: ArrayLike) -> None:
        self._initial = as_vector(position, 2, "position")
        self._p = self._initial.copy()
        self._v = np.zeros(2)

    @property
    def position(self) -> NDArray[np.float64]:
        """Current centre (x, y) [m] (a copy)."""
        return self._p.copy()

    @property
    def velocity(self) -> NDArray[np.float64]:
        """Current velocity (vx, vy) [m/s] (a copy)."""
        return self._v.copy()

    def reset(self) -> None:
        """Return to the initial state."""
        self._p = self._initial.copy()
        self._reset()

    @abstractmethod
    def _reset(self) -> None: ...

    @abstractmethod
    def step(self, dt: float) -> None:
        """Advance by ``dt`` [s]."""

    def copy(self) -> MotionModel:
        """An independent deep copy."""
        return copy.deepcopy(self)


class Static(MotionModel):
    """An obstacle that never moves.

    Args:
        position: Centre (x, y) [m].
    """

    def _reset(self) -> None:
        self._v = np.zeros(2)

    def step(self, dt: float) -> None:
        """Nothing moves."""


class ConstantVelocity(MotionModel):
    """Straight-line motion at a constant velocity.

    Args:
        position: Initial centre (x, y) [m].
        velocity: (vx, vy) [m/s].
    """

    def __init__(self, position: ArrayLike, velocity: ArrayLike) -> None:
        super().__init__(position)
        self._v0 = as_vector(velocity, 2, "velocity")
        self._v = self._v0.copy()

    def _reset(self) -> None:
        self._v = self._v0.copy()

    def step(self, dt: float) -> None:
        """Move by velocity·dt."""
        self._p = self._p + self._v * dt


class Waypoints(MotionModel):
    """Motion along a polyline at constant speed.

    Args:
        waypoints: At least two points (x, y) [m]; the obstacle starts at the first.
        speed: Speed along the path [m/s], > 0.
        loop: After the last point, go straight back to the first (``True``) or retrace the path
            backwards (``False``, ping-pong).
        stop_at_end: Stop at the last point instead (overrides ``loop``).
    """

    def __init__(
        self, waypoints: ArrayLike, speed: float, loop: bool = False, stop_at_end: bool = False
    ) -> None:
        pts = np.asarray(waypoints, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError(f"waypoints must have shape (K>=2, 2), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("waypoints must be finite")
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be finite and > 0, got {speed!r}")
        super().__init__(pts[0])
        if loop and not stop_at_end:
            pts = np.vstack([pts, pts[:1]])
        seg = np.diff(pts, axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        if np.any(lengths <= 0):
            raise ValueError("consecutive waypoints must differ")
        self._pts = pts
        self._cum = np.concatenate(([0.0], np.cumsum(lengths)))
        self.speed = float(speed)
        self.loop = bool(loop)
        self.stop_at_end = bool(stop_at_end)
        self._s = 0.0  # [m] arc length travelled
        self._v = self._velocity_at(0.0)

    def _reset(self) -> None:
        self._s = 0.0
        self._v = self._velocity_at(0.0)

    def _path_coordinate(self, s: float) -> tuple[float, float]:
        """Map travelled distance s to (distance along the polyline, direction sign)."""
        total = float(self._cum[-1])
        if self.stop_at_end:
            return min(s, total), 1.0
        if self.loop:
            return s % total, 1.0
        period = s % (2.0 * total)
        return (period, 1.0) if period <= total else (2.0 * total - period, -1.0)

    def _point_at(self, s: float) -> NDArray[np.float64]:
        d, _ = self._path_coordinate(s)
        k = int(np.clip(np.searchsorted(self._cum, d, side="right") - 1, 0, len(self._cum) - 2))
        frac = (d - self._cum[k]) / (self._cum[k + 1] - self._cum[k])
        return self._pts[k] + frac * (self._pts[k + 1] - self._pts[k])

    def _velocity_at(self, s: float) -> NDArray[np.float64]:
        total = float(self._cum[-1])
        if self.stop_at_end and s >= total:
            return np.zeros(2)
        d, sign = self._path_coordinate(s)
        # Direction of the segment being traversed (just ahead in the direction of travel).
        probe = d + 1e-9 * sign
        k = int(np.clip(np.searchsorted(self._cum, probe, side="right") - 1, 0, len(self._cum) - 2))
        seg = self._pts[k + 1] - self._pts[k]
        return sign * self.speed * seg / np.hypot(seg[0], seg[1])

    def step(self, dt: float) -> None:
        """Advance ``speed·dt`` along the path."""
        self._s += self.speed * dt
        self._p = self._point_at(self._s)
        self._v = self._velocity_at(self._s)


class Segment(Waypoints):
    """From ``start`` to ``end`` at constant ``speed``, then stop (the paper's moving obstacles).

    Args:
        start: Initial centre (x, y) [m].
        end: Final centre (x, y) [m].
        speed: [m/s], > 0.
    """

    def __init__(self, start: ArrayLike, end: ArrayLike, speed: float) -> None:
        super().__init__(np.array([as_vector(start, 2, "start"), as_vector(end, 2, "end")]), speed,
                         stop_at_end=True)


class Bouncing(MotionModel):
    """Constant speed, reflected specularly by the walls of a rectangular arena.

    Args:
        position: Initial centre (x, y) [m], inside the arena shrunk by ``radius``.
        velocity: Initial (vx, vy) [m/s].
        bounds: Arena (x_min, x_max, y_min, y_max) [m].
        radius: Obstacle radius [m]: the disc, not the centre, bounces off the walls.
    """

    def __init__(
        self, position: ArrayLike, velocity: ArrayLike, bounds: ArrayLike, radius: float
    ) -> None:
        super().__init__(position)
        b = as_vector(bounds, 4, "bounds")
        lo = np.array([b[0], b[2]]) + radius
        hi = np.array([b[1], b[3]]) - radius
        if np.any(hi <= lo):
            raise ValueError(f"bounds {b.tolist()} too small for radius {radius}")
        if np.any(self._initial < lo - 1e-12) or np.any(self._initial > hi + 1e-12):
            raise ValueError(f"position {self._initial.tolist()} outside the arena for radius {radius}")
        self._lo, self._hi = lo, hi
        self._v0 = as_vector(velocity, 2, "velocity")
        self._v = self._v0.copy()

    def _reset(self) -> None:
        self._v = self._v0.copy()

    def step(self, dt: float) -> None:
        """Move and fold the motion back into the arena (any number of bounces)."""
        span = self._hi - self._lo
        raw = self._p - self._lo + self._v * dt
        period = np.mod(raw, 2.0 * span)
        reflected = period > span
        self._p = self._lo + np.where(reflected, 2.0 * span - period, period)
        # Direction after the step: flipped once per reflection.
        flips = np.floor(raw / span).astype(int)
        direction = np.where(flips % 2 == 0, 1.0, -1.0)
        self._v = self._v * direction


@dataclass
class Obstacle:
    """A circular obstacle: a radius and a motion model.

    Attributes:
        radius: Disc radius [m], > 0.
        motion: How its centre moves.
    """

    radius: float
    motion: MotionModel

    def __post_init__(self) -> None:
        if isinstance(self.radius, bool) or not isinstance(self.radius, (int, float, np.floating)):
            raise TypeError(f"radius must be a number, got {type(self.radius).__name__}")
        if not math.isfinite(self.radius) or self.radius <= 0:
            raise ValueError(f"radius must be finite and > 0, got {self.radius!r}")
        self.radius = float(self.radius)


class ObstacleSet:
    """All obstacles of a scene, with array views for the barrier computations.

    Args:
        obstacles: The obstacles (copied, so a scene can be reused).
    """

    def __init__(self, obstacles: list[Obstacle] | tuple[Obstacle, ...]) -> None:
        self.obstacles = [Obstacle(o.radius, o.motion.copy()) for o in obstacles]
        self.radii = np.array([o.radius for o in self.obstacles], dtype=np.float64).reshape(-1)
        self.radii.setflags(write=False)
        self._refresh()

    def __len__(self) -> int:
        return len(self.obstacles)

    def _refresh(self) -> None:
        n = len(self.obstacles)
        self.positions = np.array([o.motion._p for o in self.obstacles]).reshape(n, 2)
        self.velocities = np.array([o.motion._v for o in self.obstacles]).reshape(n, 2)

    def reset(self) -> None:
        """Every obstacle back to its initial state."""
        for o in self.obstacles:
            o.motion.reset()
        self._refresh()

    def step(self, dt: float) -> None:
        """Advance every obstacle by ``dt`` [s]."""
        for o in self.obstacles:
            o.motion.step(dt)
        self._refresh()
