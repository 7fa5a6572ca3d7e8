"""The vector filter's proposals, per-step info and episode counters, each in one compiled pass.

At the N of RL training (8–64 worlds) a step's cost is its count of numpy calls, not their arithmetic: building the
``filter_*`` info arrays and the episode counters took ~20 numpy calls (≈ 35 µs at N = 8, more than the engine's
kernels). :func:`info_kernel` writes them all in one loop over worlds; the face allocates the fresh output arrays
(the info holds new arrays every step, as a user may keep them) and turns the three code arrays into names
(``filter_status``, ``filter_fallback``, ``filter_plan``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cbf_gym.control.horizon_kernels import KIND_NONE

__all__ = ["info_kernel", "scale_kernel"]

F64 = NDArray[np.float64]
B = NDArray[np.bool_]


@njit(cache=True, nogil=True, error_model="numpy")
def scale_kernel(actions: F64, u_max: F64, out: F64) -> bool:
    """Normalised proposals clipped to [-1, 1] and scaled to physical units; ``False`` if any is NaN or inf.

    Args:
        actions: Normalised proposals (N, 2).
        u_max: (v_max, ω_max) [m/s, rad/s].
        out: Written: ``clip(actions, -1, 1) · u_max`` (N, 2) [m/s, rad/s] (meaningless when ``False``).
    """
    finite = True
    for e in range(actions.shape[0]):
        for j in range(2):
            a = actions[e, j]
            finite &= math.isfinite(a)
            out[e, j] = min(max(a, -1.0), 1.0) * u_max[j]
    return finite


@njit(cache=True, nogil=True, error_model="numpy")
def info_kernel(proposed: F64, u: F64, u_max: F64, ok: B, delta: F64, kind: NDArray[np.int8], clear: F64,
                active: B, shortcut: B, live: B, threshold: float, count: bool, steps: NDArray[np.int64],
                interventions: NDArray[np.int64], infeasible: NDArray[np.int64], unverified: NDArray[np.int64],
                correction_sum: F64, out_exec: F64, out_norm: F64, out_corr: F64, out_int: B, out_slack: F64,
                out_active: B, out_kind: NDArray[np.int8], out_clear: F64) -> None:
    """Every world's info entries and, with ``count``, its episode counters (in place).

    Args:
        proposed: Physical proposals (N, 2) [m/s, rad/s].
        u: Executed inputs (N, 2) [m/s, rad/s] (the engine's result).
        u_max: (v_max, ω_max) [m/s, rad/s].
        ok: The QP was solved (N,).
        delta: The CLF slack (N,) (NaN where not solved).
        kind: Plan kinds (N,).
        clear: Predicted plan clearances (N,) [m].
        active: Active rows (N, R).
        shortcut: The already-safe shortcut decided the world (N,): no row was active.
        live: Worlds stepped in this call (N,).
        threshold: Correction above which a step is an intervention [action units].
        count: Add this step to the counters (``False``: :meth:`~VectorSafetyFilter.filter` only looks).
        steps: Steps of each world's episode (N,); updated when ``count``.
        interventions: Its intervened steps (N,); updated when ``count``.
        infeasible: Its steps with an infeasible QP (N,); updated when ``count``.
        unverified: Its steps with no verified plan (plan kind ``"none"``) (N,); updated when ``count``.
        correction_sum: Summed corrections (N,) [action units]; updated when ``count``.
        out_exec: Written: the executed inputs (N, 2) [m/s, rad/s].
        out_norm: Written: the same, normalised to [-1, 1] (N, 2).
        out_corr: Written: ‖executed − proposed‖ (N,).
        out_int: Written: the correction exceeds ``threshold`` (N,).
        out_slack: Written: the slack where solved, else NaN (N,).
        out_active: Written: the active rows, none where the shortcut decided (N, R).
        out_kind: Written: the plan kind, :data:`KIND_NONE` for worlds not live (N,).
        out_clear: Written: the plan clearance, NaN for worlds not live (N,) [m].
    """
    for e in range(u.shape[0]):
        v, w = u[e, 0], u[e, 1]
        out_exec[e, 0], out_exec[e, 1] = v, w
        out_norm[e, 0], out_norm[e, 1] = v / u_max[0], w / u_max[1]
        c = np.hypot(v - proposed[e, 0], w - proposed[e, 1])
        out_corr[e] = c
        hit = c > threshold
        out_int[e] = hit
        out_slack[e] = delta[e] if ok[e] else math.nan
        cut = shortcut[e]
        for j in range(active.shape[1]):
            out_active[e, j] = active[e, j] and not cut
        on = live[e]
        k = kind[e] if on else KIND_NONE
        out_kind[e] = k
        out_clear[e] = clear[e] if on else math.nan
        if count and on:
            steps[e] += 1
            interventions[e] += hit
            infeasible[e] += not ok[e]
            correction_sum[e] += c
            unverified[e] += k == KIND_NONE

