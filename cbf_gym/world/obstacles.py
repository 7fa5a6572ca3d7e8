"""Motion models of circular obstacles, pure numpy and vectorised, sampled at the control rate.

Each model moves one obstacle centre and reports its position [m] and velocity [m/s]; the velocity is
what the time-varying CBF's ∂h/∂t uses. Models are deterministic given their construction; random
scenes draw their parameters from the environment's ``np_random`` (see :mod:`cbf_gym.world.scenarios`).

* :class:`Static` — never moves.
* :class:`ConstantVelocity` — straight line forever.
* :class:`Segment` — from a start to an end point at constant speed, then stops (the paper's dynamic
  scenario).
* :class:`Waypoints` — along a polyline at constant speed, looping, ping-ponging or stopping.
* :class:`Bouncing` — constant speed, reflected by the walls of a rectangular arena.

**Sampled motion.** Motion is sampled at the control rate: over each ``step(dt)`` an obstacle moves
exactly ``z(t0 + τ) = z(t0) + ż(t0)·τ``, τ ∈ [0, dt], at the velocity ż(t0) it reported at the step's
start, and its velocity changes only at step boundaries. The safety filter's time-varying CBF uses
∂h/∂t = −2Δ·ż_i with ż_i read at the step's start, which is exact only if obstacles hold their
velocity over the step; a bounce, corner or stop inside a step would break that (a robot can then be
hit although every QP was feasible). So at each step start, when the path distance d to the next
event (the disc touching a wall, the next waypoint, the end of a stopping path) is at most
``speed·dt``, the step's velocity is shortened to speed ``d/dt`` in the same direction; the obstacle
lands exactly on the event point at the step's end, the event is applied there (the normal
component reflected, the next segment's direction taken, or the obstacle stopped) and the next step
uses the new velocity. The reported velocity is always the one held over the coming step (planned
for the step length given at construction, 0.1 s by default, or the last one taken: a step of another
length re-plans for it first). Static and constant-velocity motion are unaffected; paths whose
events fall on step boundaries (the paper's segments: 3.2 m at 0.5 m/s = 64 steps of 0.1 s) take no
shortened step.

The arithmetic lives in compiled kernels (:mod:`cbf_gym.world.motion_compiled`, the ones the native vector env
steps): every step advances all obstacles with ``z += vz·dt`` on complex positions ``x + iy``; only at the step
ends around an event does the event kernel update the obstacles concerned. A single model steps through a set
of one, and :class:`ObstacleSet` groups a scene's obstacles by kind (:mod:`cbf_gym.world.motion_batches`), so
every path runs the same code and agrees exactly. A user-defined :class:`MotionModel` subclass that
implements ``_reset`` and ``step`` on ``self._p``/``self._v`` still works (stepped one by one; it should hold
its velocity over each step too).

Example:
    >>> obstacles = ObstacleSet([Obstacle(0.4, ConstantVelocity((0.0, 0.0), (1.0, 0.0)))])
    >>> obstacles.step(0.5)
    >>> obstacles.positions.tolist()
    [[0.5, 0.0]]
    >>> wall = ObstacleSet([Obstacle(0.5, Bouncing((0.0, 0.0), (1.0, 0.0), (-1.0, 1.0, -1.0, 1.0), 0.5))])
    >>> wall.velocities.tolist()  # 0.5 m to the wall: 5 whole steps of 0.1 s
    [[1.0, 0.0]]
    >>> for _ in range(5):
    ...     wall.step(0.1)
    >>> wall.positions.tolist(), wall.velocities.tolist()  # on the wall exactly, reflected
    ([[0.5, 0.0]], [[-1.0, 0.0]])
"""

from __future__ import annotations

import copy
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cbf_gym.core.inputs import as_vector
from cbf_gym.world.motion_batches import (
    Batch,
    BouncingBatch,
    ConstantVelocityBatch,
    GenericBatch,
    StaticBatch,
    WaypointsBatch,
)
from cbf_gym.world.obstacle_set import DEFAULT_DT, ObstacleSet, SampledMotion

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



def _check_speed(value: float, name: str, positive: bool) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value) or value < 0 or (positive and value == 0):
        raise ValueError(f"{name} must be finite and {'>' if positive else '>='} 0, got {value!r}")
    return value


class MotionModel(ABC):
    """Motion of one obstacle centre.

    Subclasses either name a vectorised batch kernel (the built-in models) or implement ``_reset``
    and ``step`` on the float arrays ``self._p`` [m] and ``self._v`` [m/s] (user-defined models).

    Args:
        position: Initial centre (x, y) [m].
    """

    def __init__(self, position: ArrayLike) -> None:
        self._initial = as_vector(position, 2, "position")
        self._p = self._initial.copy()
        self._v = np.zeros(2)

    @property
    def initial_position(self) -> NDArray[np.float64]:
        """Centre (x, y) at t = 0 [m] (a copy)."""
        return self._initial.copy()

    @property
    def position(self) -> NDArray[np.float64]:
        """Current centre (x, y) [m] (a copy)."""
        return self._p.copy()

    @property
    def velocity(self) -> NDArray[np.float64]:
        """Velocity held over the coming step (vx, vy) [m/s] (a copy)."""
        return self._v.copy()

    @property
    def max_speed(self) -> float:
        """An upper bound on the speed at any time [m/s] (``inf`` when unknown)."""
        return math.inf

    def reset(self) -> None:
        """Return to the initial state."""
        self._p = self._initial.copy()
        self._reset()

    @abstractmethod
    def _reset(self) -> None: ...

    @abstractmethod
    def step(self, dt: float) -> None:
        """Advance by ``dt`` [s]."""

    def make_batch(self, models: Sequence[MotionModel], index: slice | NDArray[np.intp]) -> Batch:
        """The kernel that advances ``models`` (all of this model's kind) at ``index`` of a set.

        The kernel must not modify ``models``; this generic one steps private copies of them.
        """
        return GenericBatch([m.copy() for m in models], index)

    def batch_key(self) -> object:
        """Models with equal keys share one batch kernel in an :class:`ObstacleSet`."""
        return ("generic", id(self))

    def copy(self) -> MotionModel:
        """An independent deep copy."""
        return copy.deepcopy(self)


class _Batched(MotionModel):
    """A built-in model: a sampled-motion engine of one of its own kernel holds its state (built on first use).

    Its velocities are planned for steps of 0.1 s until the first :meth:`step`, then for the length
    of the last step taken.
    """

    _solo: SampledMotion | None = None

    def _solo_motion(self) -> SampledMotion:
        if self._solo is None:
            self._solo = SampledMotion([self.make_batch([self], slice(0, 1))], 1, DEFAULT_DT)
            self._sync()
        return self._solo

    def _sync(self) -> None:
        assert self._solo is not None
        z, vz = complex(self._solo.z[0]), complex(self._solo.vz[0])
        self._p = np.array([z.real, z.imag])
        self._v = np.array([vz.real, vz.imag])

    @property
    def position(self) -> NDArray[np.float64]:
        """Current centre (x, y) [m] (a copy)."""
        self._solo_motion()
        return self._p.copy()

    @property
    def velocity(self) -> NDArray[np.float64]:
        """Velocity held over the coming step (vx, vy) [m/s] (a copy)."""
        self._solo_motion()
        return self._v.copy()

    def _reset(self) -> None:
        self._solo = None  # rebuilt, at t = 0, on the next use

    def step(self, dt: float) -> None:
        """Advance by ``dt`` [s], in a straight line at :attr:`velocity`.

        Raises:
            ValueError: ``dt`` not finite and > 0.
        """
        self._solo_motion().step(dt)
        self._sync()

    def batch_key(self) -> object:
        """Every model of one class (and mode) shares a kernel."""
        return type(self).__name__


class Static(_Batched):
    """An obstacle that never moves.

    Args:
        position: Centre (x, y) [m].
    """

    @property
    def max_speed(self) -> float:
        """0 [m/s]."""
        return 0.0

    def make_batch(self, models: Sequence[MotionModel], index: slice | NDArray[np.intp]) -> Batch:
        """A kernel that does nothing."""
        return StaticBatch(_initial_complex(models), index)


class ConstantVelocity(_Batched):
    """Straight-line motion at a constant velocity.

    Args:
        position: Initial centre (x, y) [m].
        velocity: (vx, vy) [m/s].
    """

    def __init__(self, position: ArrayLike, velocity: ArrayLike) -> None:
        super().__init__(position)
        self._v0 = as_vector(velocity, 2, "velocity")

    @property
    def max_speed(self) -> float:
        """|velocity| [m/s]."""
        return float(np.hypot(*self._v0))

    def make_batch(self, models: Sequence[MotionModel], index: slice | NDArray[np.intp]) -> Batch:
        """Kernel ``z += v·dt``."""
        v0 = np.array([complex(m._v0[0], m._v0[1]) for m in models])  # type: ignore[attr-defined]
        return ConstantVelocityBatch(_initial_complex(models), v0, index)


class Waypoints(_Batched):
    """Motion along a polyline at constant speed, each waypoint reached exactly at a step's end.

    A step whose nominal travel would pass the next waypoint (or the end) is shortened to end on it;
    the next step leaves along the next segment (ping-pong: back along the same one).

    Args:
        waypoints: At least two points (x, y) [m]; the obstacle starts at the first.
        speed: Speed along the path [m/s], > 0.
        loop: After the last point, go straight back to the first (``True``) or retrace the path
            backwards (``False``, ping-pong).
        stop_at_end: Stop at the last point instead (overrides ``loop``).
        offset: Distance already travelled along the (looped or ping-ponged) path at t = 0 [m], so
            an obstacle can start part-way along it; 0 starts at the first point.
    """

    def __init__(
        self,
        waypoints: ArrayLike,
        speed: float,
        loop: bool = False,
        stop_at_end: bool = False,
        offset: float = 0.0,
    ) -> None:
        pts = np.asarray(waypoints, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2:
            raise ValueError(f"waypoints must have shape (K>=2, 2), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("waypoints must be finite")
        self.speed = _check_speed(speed, "speed", positive=True)
        self.offset = _check_speed(offset, "offset", positive=False)
        self.loop = bool(loop)
        self.stop_at_end = bool(stop_at_end)
        self.mode = "stop" if self.stop_at_end else ("loop" if self.loop else "pingpong")
        if self.mode == "loop":
            pts = np.vstack([pts, pts[:1]])
        lengths = np.hypot(*np.diff(pts, axis=0).T)
        if np.any(lengths <= 0):
            raise ValueError("consecutive waypoints must differ")
        self._pts = pts
        self._cum = np.concatenate(([0.0], np.cumsum(lengths)))
        super().__init__(pts[0])
        self._z0: NDArray[np.float64] | None = None  # position at t = 0 (after the offset), lazily

    @property
    def initial_position(self) -> NDArray[np.float64]:
        """Centre (x, y) at t = 0, ``offset`` along the path [m] (a copy)."""
        if self._z0 is None:
            z = self.make_batch([self], slice(0, 1)).starts[0][3]  # type: ignore[attr-defined]
            self._z0 = np.array([z.real, z.imag])
        return self._z0.copy()

    @property
    def max_speed(self) -> float:
        """``speed`` [m/s]."""
        return self.speed

    @property
    def points(self) -> NDArray[np.float64]:
        """The path's points (K, 2) [m], a loop's closing point included (a copy)."""
        return self._pts.copy()

    @property
    def path_length(self) -> float:
        """Length of one pass along the path [m] (including the closing leg of a loop)."""
        return float(self._cum[-1])

    def make_batch(self, models: Sequence[MotionModel], index: slice | NDArray[np.intp]) -> Batch:
        """The kernel of this model's mode (stop, loop or ping-pong)."""
        return WaypointsBatch([m._pts for m in models], [m._cum for m in models],  # type: ignore[attr-defined]
                              [m.speed for m in models], [m.offset for m in models],  # type: ignore[attr-defined]
                              self.mode, index)

    def batch_key(self) -> object:
        """Waypoint models share a kernel per mode."""
        return ("Waypoints", self.mode)


class Segment(Waypoints):
    """From ``start`` to ``end`` at constant ``speed``, then stop (the paper's moving obstacles).

    The last step ends exactly on ``end`` (shortened when ``|end − start|/speed`` is not a whole
    number of steps); the velocity is zero from then on.

    Args:
        start: Initial centre (x, y) [m].
        end: Final centre (x, y) [m].
        speed: [m/s], > 0.
    """

    def __init__(self, start: ArrayLike, end: ArrayLike, speed: float) -> None:
        super().__init__(np.array([as_vector(start, 2, "start"), as_vector(end, 2, "end")]), speed,
                         stop_at_end=True)


class Bouncing(_Batched):
    """Constant speed, reflected specularly by the walls of a rectangular arena.

    The disc touches a wall exactly at a step's end (that step shortened when needed) and the
    normal velocity component is reversed for the next step, so at most one bounce per step; the
    centre never leaves the arena shrunk by ``radius``.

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
        radius = _check_speed(radius, "radius", positive=True)
        b = as_vector(bounds, 4, "bounds")
        lo = np.array([b[0], b[2]]) + radius
        hi = np.array([b[1], b[3]]) - radius
        if np.any(hi <= lo):
            raise ValueError(f"bounds {b.tolist()} too small for radius {radius}")
        if np.any(self._initial < lo - 1e-12) or np.any(self._initial > hi + 1e-12):
            raise ValueError(f"position {self._initial.tolist()} outside the arena for radius {radius}")
        self._lo, self._hi = lo, hi
        self._v0 = as_vector(velocity, 2, "velocity")

    @property
    def max_speed(self) -> float:
        """|velocity| [m/s] (reflections keep the speed; shortened steps are slower)."""
        return float(np.hypot(*self._v0))

    def make_batch(self, models: Sequence[MotionModel], index: slice | NDArray[np.intp]) -> Batch:
        """Kernel that moves and folds the motion back into each arena."""
        v0 = np.array([complex(m._v0[0], m._v0[1]) for m in models])  # type: ignore[attr-defined]
        lo = np.array([m._lo for m in models])  # type: ignore[attr-defined]
        hi = np.array([m._hi for m in models])  # type: ignore[attr-defined]
        return BouncingBatch(_initial_complex(models), v0, lo, hi, index)


def _initial_complex(models: Sequence[MotionModel]) -> NDArray[np.complex128]:
    return np.array([complex(m._initial[0], m._initial[1]) for m in models], dtype=np.complex128)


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
        self.radius = _check_speed(self.radius, "radius", positive=True)
        if not isinstance(self.motion, MotionModel):
            raise TypeError(f"motion must be a MotionModel, got {type(self.motion).__name__}")
