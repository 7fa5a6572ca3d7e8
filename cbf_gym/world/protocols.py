"""The small structural contracts between obstacle models and the engine that steps them.

The motion loaders (:mod:`cbf_gym.world.motion_batches`) and the set (:mod:`cbf_gym.world.obstacle_set`)
need only these few attributes of the public model classes of :mod:`cbf_gym.world.obstacles`; naming
them here keeps the dependency one-way (obstacles → obstacle_set → motion_batches → protocols).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ["BatchFactory", "ObstacleLike", "SteppedModel"]


class SteppedModel(Protocol):
    """A motion model that steps itself (what a generic batch drives, one model at a time)."""

    _p: NDArray[np.float64]  # current position [m], shape (2,)
    _v: NDArray[np.float64]  # velocity held over the coming step [m/s], shape (2,)

    def reset(self) -> None:
        """Back to the initial state."""

    def step(self, dt: float) -> None:
        """Advance by ``dt`` [s]."""


class BatchFactory(Protocol):
    """A motion model as the set sees it: a speed bound and how to group it into a batch."""

    @property
    def max_speed(self) -> float:
        """Largest speed the model ever reaches [m/s]."""

    def batch_key(self) -> object:
        """Models with equal keys share one batch."""

    def make_batch(self, models: Sequence[BatchFactory], index: slice | NDArray[np.intp]) -> object:
        """The batch (a :class:`~cbf_gym.world.motion_batches.Batch`) that steps ``models``."""


class ObstacleLike(Protocol):
    """An obstacle as the set sees it: a radius [m] and a motion model."""

    @property
    def radius(self) -> float:
        """Disc radius [m]."""

    @property
    def motion(self) -> BatchFactory:
        """The motion model."""
