"""The set of a scene's obstacles, advanced together, their motion sampled at the control rate.

Re-exported by :mod:`cbf_gym.world.obstacles` (``from cbf_gym.world.obstacles import ObstacleSet``).

Sampled motion: over each :meth:`ObstacleSet.step` of ``dt`` every obstacle moves in a straight line
at the velocity the set reported at the step's start (:attr:`ObstacleSet.velocities`,
:attr:`ObstacleSet.vz`), ``z(t0 + τ) = z(t0) + ż(t0)·τ`` for τ ∈ [0, dt]; velocities change only at
step boundaries. A bounce, corner or stop that would fall inside a step is moved to its end: that
step's velocity is shortened (same direction) so the obstacle lands exactly on the event point, and
the event is applied there. This is what a safety filter's time-varying CBF assumes
(∂h/∂t = −2Δ·ż_i with ż_i held over the step); see :mod:`cbf_gym.world.motion_compiled` for the rule.

:class:`SampledMotion` is the engine behind both a set and a single built-in model: one world of the compiled
motion state (:class:`~cbf_gym.world.motion_rows.MotionRows`, the native vector env's too), the period, and
``z += vz·dt`` per step, calling the event kernel only at the step ends around an event.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.params import SimParams
from cbf_gym.world.motion_batches import Batch, GenericBatch
from cbf_gym.world.motion_rows import MotionRows, check_period

if TYPE_CHECKING:
    from cbf_gym.world.protocols import ObstacleLike

__all__ = ["DEFAULT_DT", "ObstacleSet", "SampledMotion", "check_period", "group_batches"]

DEFAULT_DT: float = SimParams().dt  # [s] the paper's control period (0.1 s)


def group_batches(obstacles: Sequence[ObstacleLike]) -> list[Batch]:
    """One loader per motion kind of ``obstacles`` (models with equal ``batch_key()``), at their indices."""
    groups: dict[object, list[int]] = {}
    for i, o in enumerate(obstacles):
        groups.setdefault(o.motion.batch_key(), []).append(i)
    batches = []
    for members in groups.values():
        idx = np.array(members, dtype=np.intp)
        index: slice | NDArray[np.intp] = (
            slice(members[0], members[-1] + 1) if members[-1] - members[0] + 1 == len(members) else idx
        )
        models = [obstacles[i].motion for i in members]
        batches.append(models[0].make_batch(models, index))
    return batches


class _LiveViews:
    """Pickling for a class whose ``z`` and ``vz`` are views of its state: dropped, then rebuilt by ``_make_views``."""

    def _make_views(self) -> None:
        raise NotImplementedError

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        del state["z"], state["vz"]  # views: pickling would turn them into stale copies
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._make_views()


class SampledMotion(_LiveViews):
    """Positions, velocities and clock of some batches' obstacles, one world of compiled motion state.

    The velocities in :attr:`vz` are always those held over the coming step, planned for a step of
    :attr:`period`. A step of another length re-plans for it first, and that length becomes the period. A step
    is ``z += vz·dt`` and, only when an obstacle is due, the compiled events
    (:func:`~cbf_gym.world.motion_compiled.motion_kernel`); user-defined models step themselves.

    Args:
        batches: The batches; together they cover indices 0 … n−1 once each.
        n: Number of obstacles.
        dt: Initial period [s] (also the period after :meth:`reset`).

    Attributes:
        rows: The state, a one-world :class:`~cbf_gym.world.motion_rows.MotionRows`.
        z: Positions, complex (n,) [m] (a view of ``rows.z[0]``).
        vz: Velocities held over the coming step, complex (n,) [m/s].
        period: Length of the step the velocities are planned for [s].
    """

    def __init__(self, batches: Sequence[Batch], n: int, dt: float) -> None:
        self.batches = list(batches)
        self.generic = [b for b in self.batches if isinstance(b, GenericBatch)]
        self.dt0 = self.period = check_period(dt)
        self.rows = MotionRows(1, n, self.dt0, points=max((b.points for b in self.batches), default=2))
        self.rows.mask[0] = True
        self.t_due = math.inf  # [s] earliest due time of any obstacle
        self._clock = 0.0  # [s] the clock as a Python float (rows.clock[0] is written before each kernel call)
        self._make_views()
        self.reset()

    def _make_views(self) -> None:
        self.z, self.vz = self.rows.z[0], self.rows.vz[0]

    @property
    def clock(self) -> float:
        """Time since the reset [s]."""
        return self._clock

    def reset(self) -> None:
        """Back to t = 0, planned for the initial period."""
        self._clock, self.period = 0.0, self.dt0
        for b in self.batches:
            b.reset(self.rows)
        self.plan(self.period)

    def plan(self, dt: float) -> None:
        """Re-plan the coming step for a length ``dt`` [s] (which becomes the period)."""
        self.period = self.rows.dt = check_period(dt)
        self.rows.clock[0] = self._clock
        self.t_due = self.rows.plan(self.period)

    def step(self, dt: float) -> None:
        """Advance by ``dt`` [s]: straight lines at the held velocities, then the due events."""
        if dt != self.period:
            self.plan(dt)
        z = self.z
        z += self.vz * dt
        self._clock = clock = self._clock + dt
        if clock >= self.t_due:
            self.rows.clock[0] = clock
            self.t_due = self.rows.events(dt)
        for b in self.generic:
            b.update(self.rows, dt)


class ObstacleSet(_LiveViews):
    """All obstacles of a scene, advanced together by vectorised kernels (motion sampled at ``dt``).

    The set starts from the obstacles' initial states (t = 0). Positions and velocities live in
    complex arrays ``x + iy``: :attr:`z` and :attr:`vz` are read-only live views of them (for hot
    loops), :attr:`positions` and :attr:`velocities` fresh (N, 2) float copies. The velocities are
    always those held over the coming step of :attr:`dt`; a :meth:`step` of another length re-plans
    the coming step for that length first (and it becomes :attr:`dt`). The obstacles in
    :attr:`obstacles` are templates: the set reads their parameters and never modifies them (a
    user-defined model is stepped through a private copy), so one scene can feed many sets.

    Args:
        obstacles: The obstacles.
        dt: Control period the velocities are planned for [s], > 0 (default: the paper's 0.1 s).

    Raises:
        ValueError: ``dt`` not finite and > 0.
    """

    def __init__(self, obstacles: Sequence[ObstacleLike], dt: float = DEFAULT_DT) -> None:
        self.obstacles = tuple(obstacles)
        self.radii = np.array([float(o.radius) for o in self.obstacles], dtype=np.float64)
        self.radii.setflags(write=False)
        self.max_speed = max((o.motion.max_speed for o in self.obstacles), default=0.0)
        self._motion = SampledMotion(group_batches(self.obstacles), len(self.obstacles), dt)
        self._make_views()

    def _make_views(self) -> None:
        self.z = self._motion.z.view()
        self.z.setflags(write=False)
        self.vz = self._motion.vz.view()
        self.vz.setflags(write=False)

    @property
    def has_user_models(self) -> bool:
        """Whether a user-defined :class:`~cbf_gym.world.obstacles.MotionModel` (no compiled kernel) is in the set."""
        return bool(self._motion.generic)

    def __len__(self) -> int:
        return len(self.obstacles)

    @property
    def positions(self) -> NDArray[np.float64]:
        """Current centres, shape (N, 2) [m] (a new array)."""
        return self._motion.z.view(np.float64).reshape(-1, 2).copy()

    @property
    def velocities(self) -> NDArray[np.float64]:
        """Velocities held over the coming step, shape (N, 2) [m/s] (a new array)."""
        return self._motion.vz.view(np.float64).reshape(-1, 2).copy()

    def live_arrays(self) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
        """Writable (1, N) views of the live complex centres and velocities, updated in place by :meth:`step`.

        For compiled kernels that only read them (writable, as the vector env's arrays are, so that both envs run
        the same compiled kernels); :attr:`z` and :attr:`vz` are the read-only faces of the same memory.
        """
        return self._motion.rows.z, self._motion.rows.vz

    @property
    def dt(self) -> float:
        """Length of the step the velocities are planned for [s]."""
        return self._motion.period

    @property
    def time(self) -> float:
        """Time since the reset [s]."""
        return self._motion.clock

    def reset(self) -> None:
        """Every obstacle back to its initial state, planned for the constructor's ``dt``."""
        self._motion.reset()

    def step(self, dt: float) -> None:
        """Advance every obstacle by ``dt`` [s], in a straight line at its reported velocity.

        Raises:
            ValueError: ``dt`` not finite and > 0.
        """
        self._motion.step(dt)
