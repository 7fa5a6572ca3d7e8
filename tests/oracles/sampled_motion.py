"""Oracle: the sampled-motion rule of one set in scalar Python (the former ``ObstacleSet`` engine), per motion kind.

The production rule is compiled (:mod:`cbf_gym.world.motion_compiled`: the env, single and vector, and every
built-in model step there); this copy — the rule as first written, one obstacle at a time, batch by batch — checks
it: :func:`oracle_motion` builds it for the obstacles of a scene, from the same batch arguments the production
loaders (:mod:`cbf_gym.world.motion_batches`) hold.

**Sampled motion.** Every obstacle holds one velocity over each step of length dt and changes it only at step
boundaries; an event (a bouncing disc touching a wall, a waypoint corner, a ping-pong reversal, the end of a stopping
path) that would fall inside a step is moved to its end: that step's velocity is shortened, same direction, to speed
``d/dt``, so the obstacle lands exactly on the event point, and the event is applied there.
"""

from __future__ import annotations

import bisect
import itertools
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from cbf_gym.world import motion_batches as mb
from cbf_gym.world.motion_compiled import AT_EVENT, EVENT_GUARD, wall_contact
from cbf_gym.world.motion_rows import check_period

if TYPE_CHECKING:
    from cbf_gym.world.protocols import SteppedModel

__all__ = ["SampledMotion", "oracle_motion"]

Index = slice | NDArray[np.intp]
Complex = NDArray[np.complex128]



def _where(index: Index) -> list[int]:
    if isinstance(index, slice):
        return list(range(index.start or 0, index.stop))
    return [int(i) for i in index]


class Batch(ABC):
    """Obstacles of one motion kind, stepped together by a :class:`SampledMotion`.

    Args:
        index: Where the obstacles sit in the engine's arrays (a slice or an index array).

    Attributes:
        index: As given.
        where: The same positions as a list of ints.
        t_due: Clock [s] from which the engine must call :meth:`update` at a step end (``inf``:
            never, ``-inf``: every step).
        passive: ``True`` for kinds without events (never planned or updated after the reset).
    """

    passive = False

    def __init__(self, index: Index) -> None:
        self.index = index
        self.where = _where(index)
        self.t_due = math.inf

    @abstractmethod
    def reset(self, z: Complex, vz: Complex) -> None:
        """Write the state at t = 0: positions [m] and nominal velocities [m/s] (not yet planned)."""

    def plan(self, z: Complex, vz: Complex, clock: float, dt: float) -> None:
        """Write the velocities every obstacle holds over the step of ``dt`` [s] starting at ``clock`` [s].

        This default, for kinds without events, keeps the velocities and is never due.
        """
        self.t_due = math.inf

    def update(self, z: Complex, vz: Complex, clock: float, dt: float) -> None:
        """At the end (``clock`` [s]) of a step of ``dt`` [s]: apply due events, plan the next step.

        This default only plans.
        """
        self.plan(z, vz, clock, dt)


class StaticBatch(Batch):
    """Obstacles that never move.

    Args:
        z0: Positions (G,) [m].
        index: Their place in the engine's arrays.
    """

    passive = True

    def __init__(self, z0: Complex, index: Index) -> None:
        super().__init__(index)
        self.z0 = z0

    def reset(self, z: Complex, vz: Complex) -> None:
        """Positions to ``z0``, velocities to zero."""
        z[self.index] = self.z0
        vz[self.index] = 0.0


class ConstantVelocityBatch(Batch):
    """Straight lines forever (no events).

    Args:
        z0: Initial positions (G,) [m].
        v0: Velocities (G,) [m/s].
        index: Their place in the engine's arrays.
    """

    passive = True

    def __init__(self, z0: Complex, v0: Complex, index: Index) -> None:
        super().__init__(index)
        self.z0, self.v0 = z0, v0

    def reset(self, z: Complex, vz: Complex) -> None:
        """Initial positions and the constant velocities."""
        z[self.index] = self.z0
        vz[self.index] = self.v0


class EventBatch(Batch):
    """Obstacles with events, planned one by one (scalar arithmetic on the few that are due).

    A subclass implements :meth:`_plan_one`, which calls :meth:`_hold` with the distance to the
    obstacle's next event, and :meth:`_apply_event`, the event itself (called once the obstacle
    stands on the event point).

    Args:
        index: Their place in the engine's arrays.
    """

    def __init__(self, index: Index) -> None:
        super().__init__(index)
        g = len(self.where)
        self.due = [math.inf] * g  # [s] per obstacle: clock from which it needs an update
        self.pending = [False] * g  # its coming step ends on its event point
        self.target = [0j] * g  # [m] that event point

    def plan(self, z: Complex, vz: Complex, clock: float, dt: float) -> None:
        """Plan every obstacle's coming step from its state now (idempotent)."""
        for j in range(len(self.where)):
            self._plan_one(j, z, vz, clock, dt)
        self.t_due = min(self.due, default=math.inf)

    def update(self, z: Complex, vz: Complex, clock: float, dt: float) -> None:
        """For each due obstacle: land on its event point and apply the event if pending; then plan."""
        due, pending = self.due, self.pending
        for j in range(len(due)):
            if due[j] <= clock:
                if pending[j]:
                    z[self.where[j]] = self.target[j]  # exact, free of the z += vz·dt rounding
                    pending[j] = False
                    self._apply_event(j)
                self._plan_one(j, z, vz, clock, dt)
        self.t_due = min(due)

    def _hold(self, j: int, p: complex, vz: Complex, clock: float, dt: float, distance: float, speed: float,
              target: complex, velocity: complex) -> None:
        """Set obstacle ``j``'s velocity for the coming step and its due time.

        Args:
            j: Obstacle (row of this batch).
            p: Its position now [m].
            vz: The engine's velocities (written) [m/s].
            clock: Now [s].
            dt: The coming step [s].
            distance: Path distance to the next event [m] (``inf``: none).
            speed: Nominal speed [m/s].
            target: The event point [m].
            velocity: The nominal velocity [m/s].
        """
        if distance <= speed * dt + AT_EVENT:  # the event falls in this step: land on it at the end
            self.pending[j] = True
            self.target[j] = target
            vz[self.where[j]] = (target - p) / dt
            self.due[j] = clock + dt - EVENT_GUARD
        else:
            self.pending[j] = False
            vz[self.where[j]] = velocity
            self.due[j] = (clock + (distance - AT_EVENT) / speed - dt - EVENT_GUARD if distance < math.inf
                           else math.inf)

    @abstractmethod
    def _plan_one(self, j: int, z: Complex, vz: Complex, clock: float, dt: float) -> None: ...

    @abstractmethod
    def _apply_event(self, j: int) -> None: ...


class BouncingBatch(EventBatch):
    """Constant speed inside per-obstacle boxes, reflected specularly by the walls.

    The event is the disc touching a wall (its centre reaching the box shrunk by the radius); at a
    corner both components reflect at once.

    Args:
        z0: Initial positions (G,) [m] (clamped into the boxes).
        v0: Initial velocities (G,) [m/s].
        lo: Lowest allowed centre (x, y) per obstacle, (G, 2) [m] (the arena shrunk by the radius).
        hi: Highest allowed centre, (G, 2) [m].
        index: Their place in the engine's arrays.
    """

    def __init__(self, z0: Complex, v0: Complex, lo: NDArray[np.float64], hi: NDArray[np.float64],
                 index: Index) -> None:
        super().__init__(index)
        lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
        x0 = np.clip(z0.real, lo[:, 0], hi[:, 0])
        y0 = np.clip(z0.imag, lo[:, 1], hi[:, 1])
        self.z0 = (x0 + 1j * y0).astype(np.complex128)
        self.v0 = [complex(v) for v in v0]
        self.box = [(float(a[0]), float(b[0]), float(a[1]), float(b[1])) for a, b in zip(lo, hi, strict=True)]
        self.speed = [abs(v) for v in self.v0]
        self.v = list(self.v0)  # [m/s] nominal velocities (the direction after the last reflection)

    def reset(self, z: Complex, vz: Complex) -> None:
        """Initial positions and velocities."""
        z[self.index] = self.z0
        vz[self.index] = self.v0
        self.v = list(self.v0)

    def _plan_one(self, j: int, z: Complex, vz: Complex, clock: float, dt: float) -> None:
        w = self.where[j]
        p = complex(z[w])
        x, y = p.real, p.imag
        vx, vy = self.v[j].real, self.v[j].imag
        x_lo, x_hi, y_lo, y_hi = self.box[j]
        # On a wall and moving out of the box: the (landed) event, reflect now.
        if (vx > 0.0 and x >= x_hi - AT_EVENT) or (vx < 0.0 and x <= x_lo + AT_EVENT):
            vx = -vx
        if (vy > 0.0 and y >= y_hi - AT_EVENT) or (vy < 0.0 and y <= y_lo + AT_EVENT):
            vy = -vy
        self.v[j] = v = complex(vx, vy)
        t, xt, yt = wall_contact(x, y, vx, vy, x_lo, x_hi, y_lo, y_hi)  # [s] to the next wall contact, where
        speed = self.speed[j]
        if t == math.inf:
            self._hold(j, p, vz, clock, dt, math.inf, speed, p, v)
            return
        self._hold(j, p, vz, clock, dt, speed * t, speed, complex(xt, yt), v)

    def _apply_event(self, j: int) -> None:
        """Nothing to do here: :meth:`_plan_one` reflects a component standing on its wall."""


class WaypointsBatch(EventBatch):
    """Constant speed along polylines, all in one mode; corners, reversals and the end are the events.

    Modes: ``"loop"`` (the closing leg is part of the path), ``"pingpong"`` (retrace backwards) and
    ``"stop"`` (halt at the last point). Between events an obstacle moves along its current segment;
    at every event it is put exactly on the waypoint, so it never drifts off its path.

    Args:
        points: Per path, its points (K_g, 2) [m] (a loop already closed).
        cums: Per path, the arc length at each point (K_g,) [m].
        speeds: Per path, the speed [m/s].
        offsets: Arc length already travelled along the (looped or ping-ponged) path at t = 0, (G,) [m].
        mode: ``"loop"``, ``"pingpong"`` or ``"stop"``.
        index: Their place in the engine's arrays.
    """

    def __init__(self, points: Sequence[NDArray[np.float64]], cums: Sequence[NDArray[np.float64]],
                 speeds: Sequence[float], offsets: Sequence[float], mode: str, index: Index) -> None:
        super().__init__(index)
        if mode not in ("loop", "pingpong", "stop"):
            raise ValueError(f"unknown waypoint mode {mode!r}")
        self.mode = mode
        self.pts = [[complex(x, y) for x, y in np.asarray(p, dtype=np.float64).tolist()] for p in points]
        self.cum = [np.asarray(c, dtype=np.float64).tolist() for c in cums]
        self.speed = [float(s) for s in speeds]
        self.offsets = [float(o) for o in offsets]
        # [m/s] velocity along each segment
        self.vel = [[s * (b - a) / abs(b - a) for a, b in itertools.pairwise(p)]
                    for p, s in zip(self.pts, self.speed, strict=True)]
        g = len(self.pts)
        self.k = [0] * g  # current segment
        self.sign = [1] * g  # +1 forward along it, −1 backward (ping-pong)
        self.stopped = [False] * g

    def reset(self, z: Complex, vz: Complex) -> None:
        """Put every obstacle ``offset`` along its path, on the segment it moves along."""
        for j, s in enumerate(self.offsets):
            pts, cum = self.pts[j], self.cum[j]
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
            self.k[j], self.sign[j], self.stopped[j] = k, sign, stopped
            w = self.where[j]
            z[w] = pts[n] if stopped else pts[k] + (d - cum[k]) / (cum[k + 1] - cum[k]) * (pts[k + 1] - pts[k])
            vz[w] = 0.0 if stopped else sign * self.vel[j][k]

    def _next_point(self, j: int) -> complex:
        k = self.k[j]
        return self.pts[j][k + 1] if self.sign[j] > 0 else self.pts[j][k]

    def _plan_one(self, j: int, z: Complex, vz: Complex, clock: float, dt: float) -> None:
        w = self.where[j]
        p = complex(z[w])
        for _ in range(len(self.pts[j]) + 1):  # standing on the next waypoint already: take it now
            if self.stopped[j]:
                self._hold(j, p, vz, clock, dt, math.inf, self.speed[j], p, 0j)
                return
            target = self._next_point(j)
            distance = abs(target - p)
            if distance > AT_EVENT:
                break
            z[w] = p = target
            self._apply_event(j)
        self._hold(j, p, vz, clock, dt, distance, self.speed[j], target, self.sign[j] * self.vel[j][self.k[j]])

    def _apply_event(self, j: int) -> None:
        """On the next waypoint: turn onto the next segment, reverse, or stop."""
        k, last = self.k[j], len(self.pts[j]) - 2
        if self.mode == "loop":
            self.k[j] = 0 if k == last else k + 1
        elif self.mode == "stop":
            if k == last:
                self.stopped[j] = True
            else:
                self.k[j] = k + 1
        elif self.sign[j] > 0:
            if k == last:
                self.sign[j] = -1
            else:
                self.k[j] = k + 1
        elif k == 0:
            self.sign[j] = 1
        else:
            self.k[j] = k - 1


class GenericBatch(Batch):
    """User-defined models, stepped one by one through their own ``step`` (every step).

    Such a model should hold its velocity over each step, as the built-in ones do, for the safety
    filter's ∂h/∂t to be exact; nothing here enforces it.

    Args:
        models: The models (the set's private copies).
        index: Their place in the engine's arrays.
    """

    def __init__(self, models: Sequence[SteppedModel], index: Index) -> None:
        super().__init__(index)
        self.t_due = -math.inf
        self.models = list(models)

    def _write(self, z: Complex, vz: Complex) -> None:
        for i, m in zip(self.where, self.models, strict=True):
            z[i] = complex(m._p[0], m._p[1])
            vz[i] = complex(m._v[0], m._v[1])

    def reset(self, z: Complex, vz: Complex) -> None:
        """Reset every model."""
        for m in self.models:
            m.reset()
        self._write(z, vz)

    def plan(self, z: Complex, vz: Complex, clock: float, dt: float) -> None:
        """Nothing: the models plan themselves."""
        self.t_due = -math.inf

    def update(self, z: Complex, vz: Complex, clock: float, dt: float) -> None:
        """Step every model by ``dt`` [s]."""
        for m in self.models:
            m.step(dt)
        self._write(z, vz)


class SampledMotion:
    """Positions, velocities and clock of some batches, advanced in steps (sampled motion).

    The velocities in :attr:`vz` are always those held over the coming step, planned for a step of
    :attr:`period`. A step of another length re-plans for it first, and that length becomes the
    period.

    Args:
        batches: The batches; together they cover indices 0 … n−1 once each.
        n: Number of obstacles.
        dt: Initial period [s] (also the period after :meth:`reset`).

    Attributes:
        z: Positions, complex (n,) [m].
        vz: Velocities held over the coming step, complex (n,) [m/s].
        clock: Time since the reset [s].
        period: Length of the step the velocities are planned for [s].
    """

    def __init__(self, batches: Sequence[Batch], n: int, dt: float) -> None:
        self.z = np.zeros(n, dtype=np.complex128)
        self.vz = np.zeros(n, dtype=np.complex128)
        self.batches = list(batches)
        self.active = [b for b in self.batches if not b.passive]
        self.dt0 = self.period = check_period(dt)
        self.clock = 0.0
        self.t_due = math.inf  # [s] earliest due time of any batch
        self.reset()

    def reset(self) -> None:
        """Back to t = 0, planned for the initial period."""
        self.clock, self.period = 0.0, self.dt0
        for b in self.batches:
            b.reset(self.z, self.vz)
        self.plan(self.period)

    def plan(self, dt: float) -> None:
        """Re-plan the coming step for a length ``dt`` [s] (which becomes the period)."""
        self.period = check_period(dt)
        for b in self.active:
            b.plan(self.z, self.vz, self.clock, self.period)
        self.t_due = min((b.t_due for b in self.active), default=math.inf)

    def step(self, dt: float) -> None:
        """Advance by ``dt`` [s]: straight lines at the held velocities, then the due batches."""
        if dt != self.period:
            self.plan(dt)
        z, vz = self.z, self.vz
        z += vz * dt
        self.clock = clock = self.clock + dt
        if clock >= self.t_due:
            t_due = math.inf
            for b in self.active:
                if clock >= b.t_due:
                    b.update(z, vz, clock, dt)
                t_due = min(t_due, b.t_due)
            self.t_due = t_due


def _oracle_batch(b: mb.Batch) -> Batch:
    """The oracle twin of a production loader (same arguments)."""
    if isinstance(b, mb.StaticBatch):
        return StaticBatch(b.z0, b.index)
    if isinstance(b, mb.ConstantVelocityBatch):
        return ConstantVelocityBatch(b.z0, b.v0, b.index)
    if isinstance(b, mb.BouncingBatch):
        return BouncingBatch(b.z0, b.v0, b.lo, b.hi, b.index)
    if isinstance(b, mb.WaypointsBatch):
        return WaypointsBatch(b.points_xy, b.cums, b.speeds, b.offsets, b.mode, b.index)
    assert isinstance(b, mb.GenericBatch)
    return GenericBatch([m.copy() for m in b.models], b.index)


def oracle_motion(obstacles: Sequence[object], dt: float) -> SampledMotion:
    """The oracle engine of a scene's obstacles, grouped as :class:`~cbf_gym.world.obstacles.ObstacleSet` does."""
    from cbf_gym.world.obstacle_set import group_batches

    return SampledMotion([_oracle_batch(b) for b in group_batches(obstacles)], len(obstacles), dt)
