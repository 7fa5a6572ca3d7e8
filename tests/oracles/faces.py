"""Test helper: one N = 1 step of the compiled engine, in the shape the single filter reports it."""

from __future__ import annotations

from typing import Any

import numpy as np

from cbf_gym.control.engine import FALLBACK_NAMES, FilterEngine, one_world


def engine_step(engine: FilterEngine, s: Any, u: Any) -> tuple[Any, bool, bool, str, tuple[int, ...], float]:
    """``(u, ok, shortcut, fallback name, active rows, min h)`` of one engine step on SafetyState ``s``."""
    r = engine.step(one_world(s), np.asarray(u, dtype=np.float64).reshape(1, 2))
    active = () if r.shortcut[0] else tuple(np.flatnonzero(r.active[0]).tolist())
    return (r.u[0].copy(), bool(r.ok[0]), bool(r.shortcut[0]), str(FALLBACK_NAMES[r.fallback[0]]), active,
            float(r.min_h[0]))
