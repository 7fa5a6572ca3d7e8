"""Validation of user inputs shared by the env, the filters and the scene readers: vectors and normalised actions.

Each helper refuses a bad value early with a :class:`ValueError` or :class:`TypeError` naming the field, before
anything moves.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["as_vector", "clipped_action", "clipped_actions"]


def as_vector(value: ArrayLike, size: int, name: str) -> NDArray[np.float64]:
    """Convert ``value`` to a finite float64 vector of length ``size`` or raise naming ``name``.

    Args:
        value: Anything numpy can turn into a 1-D array.
        size: Required length.
        name: Field name used in the error message.

    Returns:
        A new float64 array of shape ``(size,)``.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a sequence of {size} numbers") from exc
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr.copy()


def clipped_action(action: Any) -> tuple[float, float]:
    """A normalised 2-D action, validated and clipped to [-1, 1]² (the env's and the filter's rule).

    Args:
        action: Anything numpy reads as two numbers (a float32 array from a policy, a list, ...).

    Returns:
        ``(a0, a1)`` as Python floats, each in [-1, 1].

    Raises:
        ValueError: For a wrong shape or a NaN/inf entry (naming it), before any state is touched.
    """
    if not (isinstance(action, np.ndarray) and action.shape == (2,) and action.dtype.kind == "f"):
        try:
            action = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"action must be 2 numbers, got {action!r}") from exc
        if action.shape != (2,):
            raise ValueError(f"action must have shape (2,), got {action.shape}")
    a0, a1 = action.tolist()
    if not (math.isfinite(a0) and math.isfinite(a1)):
        raise ValueError(f"action must be finite, got {[a0, a1]}")
    return min(1.0, max(-1.0, a0)), min(1.0, max(-1.0, a1))


def clipped_actions(actions: Any, n: int) -> NDArray[np.float64]:
    """N normalised 2-D actions, validated and clipped to [-1, 1]² (:func:`clipped_action`, batched).

    Args:
        actions: Anything numpy reads as an (n, 2) array of numbers.
        n: The number of worlds.

    Returns:
        A new float64 array (n, 2), each entry in [-1, 1].

    Raises:
        ValueError: For a wrong shape or a NaN/inf entry (naming the worlds), before any state is touched.
    """
    try:
        a = np.asarray(actions, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"actions must be numbers of shape ({n}, 2), got {actions!r}") from exc
    if a.shape != (n, 2):
        raise ValueError(f"actions must have shape ({n}, 2), got {a.shape}")
    if not np.isfinite(a).all():
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1)).tolist()
        raise ValueError(f"actions must be finite, got NaN/inf for worlds {bad}")
    return np.maximum(np.minimum(a, 1.0), -1.0)

