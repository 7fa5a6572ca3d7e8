"""Obstacle motion of N worlds at once: the loading of worlds into padded (N, M) compiled motion state.

The native vector env's :class:`~cbf_gym.world.motion_rows.MotionRows`: every world's obstacles sit in one row of
complex arrays ``z = x + iy`` [m] and ``vz`` [m/s] (padding rows hold zeros and never move), and a
:meth:`BatchedMotion.step` advances *all* of them by one call of the compiled
:func:`~cbf_gym.world.motion_compiled.motion_kernel` — the rule the single env's
:class:`~cbf_gym.world.obstacles.ObstacleSet` steps too (its N = 1), so a world here and the same scene there agree
exactly. The numpy forms of the rule are the tests' oracles (``tests/oracles/batched_motion.py``, vectorised;
``tests/oracles/sampled_motion.py``, scalar).

A world's row is loaded from a freshly built :class:`~cbf_gym.world.obstacles.ObstacleSet` (which has reset and
planned its first step): :meth:`BatchedMotion.load` copies its one-world state, so the scene reading and the reset
rule (waypoint offsets, clamping into boxes) are not written twice. Static, constant-velocity, bouncing and
waypoint (loop, ping-pong, stop; :class:`~cbf_gym.world.obstacles.Segment`) motion are compiled; :meth:`load`
refuses a user-defined :class:`~cbf_gym.world.obstacles.MotionModel` with a ``TypeError``, and
:meth:`load_external` takes such a set's state as rows that its own Python rule moves (the vector env writes them
back each step: slower, one set step per world).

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

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from cbf_gym.world.motion_compiled import BOUNCING, LOOP, PASSIVE, PINGPONG, STOP
from cbf_gym.world.motion_rows import STATE, MotionRows
from cbf_gym.world.obstacle_set import ObstacleSet, SampledMotion
from cbf_gym.world.obstacles import Obstacle
from cbf_gym.world.scene_random import draw_kernel

if TYPE_CHECKING:
    from cbf_gym.world.scene_random import SceneDraw

__all__ = ["BOUNCING", "LOOP", "PASSIVE", "PINGPONG", "STOP", "BatchedMotion"]

Index = NDArray[np.intp]


class BatchedMotion(MotionRows):
    """The compiled motion state of N worlds, loaded world by world from sets.

    Arguments and arrays as :class:`~cbf_gym.world.motion_rows.MotionRows`; ``dt`` is the period the loaded sets
    were planned for.
    """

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
        if motion.generic:
            raise TypeError(f"{type(motion.generic[0].models[0]).__name__} motion has no compiled kernel: load such a "
                            "set with load_external (the vector env does, for fixed scenes with user-defined models)")
        src = motion.rows
        if max(counts, default=0) > self.m or src.p > self.p:
            self._grow(max(counts, default=0), src.p)
        self._clear(rows)
        self.clock[rows] = 0.0
        total = int(sum(counts))
        if not total:
            return
        starts = np.cumsum([0, *counts[:-1]])
        dest = np.repeat(rows * self.m - starts, counts) + np.arange(total)  # flat index of each set obstacle
        p = src.p
        for name in STATE:  # the set's one-world state, row for row (its reset and first plan, not redone here)
            value, flat = getattr(src, name)[0, :total], getattr(self, "_f_" + name)
            if name == "points":
                flat[dest, :p] = value
            elif name == "seg_velocity":
                flat[dest, :p - 1] = value
            else:
                flat[dest] = value
        self._f_radii[dest] = radii
        self._f_mask[dest] = True

    def copy_rows(self, rows: Index, src: BatchedMotion, j: int) -> None:
        """Make worlds ``rows`` copies of world ``j`` of ``src`` (a fixed scene's reset state, loaded once)."""
        if src.m > self.m or src.p > self.p:
            self._grow(src.m, src.p)
        self._clear(rows)
        m, p = src.m, src.p
        for name in STATE:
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
            for name in STATE:
                getattr(self, name)[index] = getattr(src, name)[index]
            self.clock[index] = src.clock[index]
            return
        self._clear(rows)  # the columns beyond src's become padding
        for name in STATE:
            value = getattr(src, name)[rows]
            target = getattr(self, name)
            if value.ndim == 2:
                target[rows, :m] = value
            else:
                target[rows, :m, :value.shape[2]] = value
        self.clock[rows] = src.clock[rows]

