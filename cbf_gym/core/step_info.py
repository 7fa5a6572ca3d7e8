"""The ``info`` dict of the env and the filter: a plain ``dict`` that deep-copies fast.

Stable-Baselines3's ``DummyVecEnv`` deep-copies every world's ``info`` at every step (``copy.deepcopy`` of the
list of infos). The generic deep copy visits each key and value through Python's ``copy`` machinery, about 1 µs a
pair, so a filtered step's 18 keys cost ≈ 30 µs there — as much as the filter itself. :class:`StepInfo` is a
``dict`` (every ``isinstance``, ``json``, pickling and Gymnasium check sees one) whose ``__deepcopy__`` returns an
equal, independent copy the short way: immutable values (numbers, booleans, strings, ``None``, tuples of those) are
shared, exactly as ``copy.deepcopy`` shares them; numpy arrays are copied; anything else (a wrapper's nested
``episode`` dict, a user's object) goes through ``copy.deepcopy`` as before.

Example:
    >>> import copy
    >>> import numpy as np
    >>> info = StepInfo(cost=0.0, filter_executed=np.array([1.0, 0.5]), episode={"r": 1.0})
    >>> clone = copy.deepcopy(info)
    >>> clone == {"cost": 0.0, "filter_executed": clone["filter_executed"], "episode": {"r": 1.0}}
    True
    >>> clone["filter_executed"] is info["filter_executed"], clone["episode"] is info["episode"]
    (False, False)
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

__all__ = ["StepInfo"]

_ATOMIC = frozenset({bool, int, float, complex, str, bytes, type(None), np.bool_, np.float64, np.float32, np.int64,
                     np.int32})  # exact types: one hash lookup each


class StepInfo(dict):  # type: ignore[type-arg]
    """A ``dict`` of per-step information whose deep copy skips what cannot change (see the module docstring)."""

    __slots__ = ()

    def __deepcopy__(self, memo: dict[int, Any]) -> StepInfo:
        out = StepInfo(self)  # keys are strings (immutable); values replaced below where they must be copied
        memo[id(self)] = out
        atomic = _ATOMIC
        for key, value in self.items():  # immutable values (atomic, or tuples of atomic) are shared
            kind = type(value)
            if kind in atomic:
                continue
            if kind is np.ndarray and value.dtype.kind != "O":
                out[key] = value.copy()
            elif kind is not tuple or not all(type(v) in atomic for v in value):
                out[key] = copy.deepcopy(value, memo)
        return out
