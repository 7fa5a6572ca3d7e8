"""The set of a scene's obstacles, advanced together by the vectorised kernels.

Re-exported by :mod:`cbf_gym.obstacles` (``from cbf_gym.obstacles import ObstacleSet``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from cbf_gym._motion_kernels import EVENT_GUARD, Batch, StaticBatch

if TYPE_CHECKING:
    from cbf_gym.obstacles import Obstacle

__all__ = ["ObstacleSet"]


class ObstacleSet:
    """All obstacles of a scene, advanced together by vectorised kernels.

    The set starts from the obstacles' initial states (t = 0). Positions and velocities live in
    complex arrays ``x + iy``: :attr:`z` and :attr:`vz` are read-only live views of them (for hot
    loops), :attr:`positions` and :attr:`velocities` fresh (N, 2) float copies. The obstacles in
    :attr:`obstacles` are templates: the set reads their parameters and never modifies them (a
    user-defined model is stepped through a private copy), so one scene can feed many sets.

    Args:
        obstacles: The obstacles.
    """

    def __init__(self, obstacles: Sequence[Obstacle]) -> None:
        self.obstacles = tuple(obstacles)
        n = len(self.obstacles)
        self.radii = np.array([float(o.radius) for o in self.obstacles], dtype=np.float64)
        self.radii.setflags(write=False)
        self._z = np.zeros(n, dtype=np.complex128)
        self._vz = np.zeros(n, dtype=np.complex128)
        self._make_views()
        self._batches = self._group()
        self._moving = [b for b in self._batches if not isinstance(b, StaticBatch)]
        self._clock = 0.0  # [s] time since reset
        self._t_next = math.inf  # [s] earliest event of any batch, less the guard
        self.max_speed = max((o.motion.max_speed for o in self.obstacles), default=0.0)
        self.reset()

    def _group(self) -> list[Batch]:
        groups: dict[object, list[int]] = {}
        for i, o in enumerate(self.obstacles):
            groups.setdefault(o.motion.batch_key(), []).append(i)
        batches = []
        for members in groups.values():
            idx = np.array(members, dtype=np.intp)
            index: slice | NDArray[np.intp] = (
                slice(members[0], members[-1] + 1) if members[-1] - members[0] + 1 == len(members) else idx
            )
            models = [self.obstacles[i].motion for i in members]
            batches.append(models[0].make_batch(models, index))
        return batches

    def _make_views(self) -> None:
        self.z = self._z.view()
        self.z.setflags(write=False)
        self.vz = self._vz.view()
        self.vz.setflags(write=False)

    def __getstate__(self) -> dict[str, object]:
        state = self.__dict__.copy()
        del state["z"], state["vz"]  # views: pickling would turn them into stale copies
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._make_views()

    def __len__(self) -> int:
        return len(self.obstacles)

    @property
    def positions(self) -> NDArray[np.float64]:
        """Current centres, shape (N, 2) [m] (a new array)."""
        return self._z.view(np.float64).reshape(-1, 2).copy()

    @property
    def velocities(self) -> NDArray[np.float64]:
        """Current velocities, shape (N, 2) [m/s] (a new array)."""
        return self._vz.view(np.float64).reshape(-1, 2).copy()

    def reset(self) -> None:
        """Every obstacle back to its initial state."""
        self._clock = 0.0
        for b in self._batches:
            b.reset(self._z, self._vz)
        self._schedule()

    def _schedule(self) -> None:
        self._t_next = min((b.t_next for b in self._moving), default=math.inf) - EVENT_GUARD

    def step(self, dt: float) -> None:
        """Advance every obstacle by ``dt`` [s]."""
        self._clock = clock = self._clock + dt
        if clock < self._t_next:  # no bounce or corner anywhere: straight lines for all
            self._z += self._vz * dt
            return
        for b in self._moving:
            if clock < b.t_next - EVENT_GUARD:
                b.linear(self._z, self._vz, dt)
            else:
                b.event(self._z, self._vz, clock, dt)
        self._schedule()
