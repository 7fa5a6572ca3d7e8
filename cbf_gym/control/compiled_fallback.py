"""The maximin fallback of the one-step filter, compiled (numba): the fast form of ``batched_maximin``.

:func:`compiled_maximin` solves, for the worlds whose filter QP is infeasible, the same problem as
:func:`cbf_gym.control.batched_fallback.batched_maximin` (the reference; see there) with the same steps in the
same order: the row pruning, the exact projection in (v, ω, t) by active-set enumeration (the point itself,
else the nearest KKT point over every set of 1, 2 and 3 rows, first in enumeration order on ties), the clip
to the box and the "never worse than braking" guard. Opt-in through
``BatchedCBFQP(compiled_fallback=True)``: in traffic ~2 % of worlds are infeasible, so at N ≥ 64 nearly every
step pays the numpy fallback's fixed cost (~0.4 ms), several times the compiled filter itself.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cbf_gym.control.compiled_filter import F64, B, _bool

__all__ = ["compiled_maximin"]


@njit(cache=True, nogil=True, error_model="numpy")
def _maximin(worlds: NDArray[np.int64], a_hat: F64, b_hat: F64, obstacle_mask: B, wall_mask: B,
             consts: NDArray[np.void], u: F64, kind: NDArray[np.int64]) -> None:
    """:func:`cbf_gym.control.batched_fallback.batched_maximin` for the listed worlds (see there), in place.

    The projection of c = (0, 0, 1/ε) onto {z = (v, ω, t)} as ``project(..., phases=((1, 2, 3),))``: the point
    itself, else the nearest KKT point over every active set of 1, 2 and 3 rows in that order.
    """
    kc = consts[0]  # a FILTER_CONSTS record
    vmax, wmax, tol, tiny, eps_reg = kc.v_max, kc.omega_max, kc.feas_tol, kc.tiny, kc.fallback_reg
    lo0, hi0, lo1, hi1 = -vmax, vmax, -wmax, wmax
    mid0, mid1 = 0.5 * (lo0 + hi0), 0.5 * (lo1 + hi1)
    half0, half1 = 0.5 * (hi0 - lo0), 0.5 * (hi1 - lo1)
    m = obstacle_mask.shape[1]
    nr = a_hat.shape[1]
    ra = np.empty((nr + 5, 3))
    rb = np.empty(nr + 5)
    c0 = np.zeros(3)
    c0[2] = 1.0 / eps_reg
    br0, br1 = min(max(0.0, lo0), hi0), min(max(0.0, lo1), hi1)
    for e in worlds:
        upper = math.inf
        has_obs = False
        has_wall = False
        for j in range(nr):
            if j < m and obstacle_mask[e, j]:
                has_obs = True
                centre = a_hat[e, j, 0] * mid0 + a_hat[e, j, 1] * mid1 - b_hat[e, j]
                upper = min(upper, centre + (abs(a_hat[e, j, 0]) * half0 + abs(a_hat[e, j, 1]) * half1))
            elif j >= m and wall_mask[e, j - m]:
                has_wall = True
        cnt = 0
        empty = False
        for j in range(nr + 5):  # rows of z: kept obstacles (â, −1), kept walls (â, 0), the box, −t ≥ 0
            if j < nr:
                obs = j < m and obstacle_mask[e, j]
                if not (obs or (j >= m and wall_mask[e, j - m])):
                    continue
                x, y, bb = a_hat[e, j, 0], a_hat[e, j, 1], b_hat[e, j]
                low = x * mid0 + y * mid1 - bb - (abs(x) * half0 + abs(y) * half1)
                if not ((obs and low <= upper + 1e-9) or (not obs and low < 1e-7)):
                    continue
                z = -1.0 if obs else 0.0
            elif j < nr + 4:
                k = j - nr
                x = 1.0 if k == 0 else -1.0 if k == 1 else 0.0
                y = 1.0 if k == 2 else -1.0 if k == 3 else 0.0
                z = 0.0
                bb = lo0 if k == 0 else -hi0 if k == 1 else lo1 if k == 2 else -hi1
            else:
                if has_obs:
                    continue
                x, y, z, bb = 0.0, 0.0, -1.0, 0.0
            nrm = math.sqrt(x * x + y * y + z * z)
            if nrm > tiny:
                s = 1.0 / nrm
                ra[cnt, 0], ra[cnt, 1], ra[cnt, 2], rb[cnt] = x * s, y * s, z * s, bb * s
                cnt += 1
            elif bb > tol:
                empty = True
        found = False
        zb = np.empty(3)
        if not empty:
            inside = True
            for i in range(cnt):
                if ra[i, 0] * c0[0] + ra[i, 1] * c0[1] + ra[i, 2] * c0[2] - rb[i] < -tol:
                    inside = False
                    break
            if inside:
                zb[:] = c0
                found = True
            else:
                best = math.inf
                w = np.empty(3)
                for k in range(1, 4):
                    for i in range(cnt):
                        for i2 in range(i + 1 if k > 1 else cnt, cnt if k > 1 else cnt + 1):
                            for i3 in range(i2 + 1 if k > 2 else cnt, cnt if k > 2 else cnt + 1):
                                if not _vertex(ra, rb, c0, k, i, i2, i3, tol, tiny, w):
                                    continue
                                feas = True
                                for t in range(cnt):
                                    if ra[t, 0] * w[0] + ra[t, 1] * w[1] + ra[t, 2] * w[2] - rb[t] < -tol:
                                        feas = False
                                        break
                                if feas:
                                    d0, d1, d2 = w[0] - c0[0], w[1] - c0[1], w[2] - c0[2]
                                    dist = d0 * d0 + d1 * d1 + d2 * d2
                                    if dist < best:
                                        best = dist
                                        zb[:] = w
                                        found = True
        found = found and (has_obs or has_wall)
        ux, uy = br0, br1
        if found:
            ux, uy = min(max(zb[0], lo0), hi0), min(max(zb[1], lo1), hi1)
        worst, worst_brake = math.inf, math.inf
        for j in range(m):
            if obstacle_mask[e, j]:
                worst = min(worst, a_hat[e, j, 0] * ux + a_hat[e, j, 1] * uy - b_hat[e, j])
                worst_brake = min(worst_brake, a_hat[e, j, 0] * br0 + a_hat[e, j, 1] * br1 - b_hat[e, j])
        if found and worst >= worst_brake - 1e-9:
            u[e, 0], u[e, 1], kind[e] = ux, uy, 1
        else:
            u[e, 0], u[e, 1], kind[e] = br0, br1, 2


@njit(cache=True, nogil=True, error_model="numpy")
def _vertex(ra: F64, rb: F64, c0: F64, k: int, i: int, i2: int, i3: int, tol: float, tiny: float, w: F64) -> bool:
    """The point where rows i (, i2, i3) of ``ra·z ≥ rb`` are active, into ``w``; whether it is dual feasible."""
    r1 = rb[i] - (ra[i, 0] * c0[0] + ra[i, 1] * c0[1] + ra[i, 2] * c0[2])
    if k == 1:
        for d in range(3):
            w[d] = c0[d] + r1 * ra[i, d]
        return r1 >= -tol
    if k == 2:
        g = ra[i, 0] * ra[i2, 0] + ra[i, 1] * ra[i2, 1] + ra[i, 2] * ra[i2, 2]
        gdet = 1.0 - g * g
        if not gdet > tiny:
            return False
        r2 = rb[i2] - (ra[i2, 0] * c0[0] + ra[i2, 1] * c0[1] + ra[i2, 2] * c0[2])
        l1 = (r1 - g * r2) / gdet
        l2 = (r2 - g * r1) / gdet
        for d in range(3):
            w[d] = c0[d] + l1 * ra[i, d] + l2 * ra[i2, d]
        return l1 >= -tol and l2 >= -tol
    # three rows: the vertex from A_S⁻¹ = [â₂×â₃, â₃×â₁, â₁×â₂]ᵀ / det, multipliers from the same cofactors
    idx = (i, i2, i3)
    cof = np.empty((3, 3))
    for r in range(3):
        p, q = idx[(r + 1) % 3], idx[(r + 2) % 3]
        cof[r, 0] = ra[p, 1] * ra[q, 2] - ra[p, 2] * ra[q, 1]
        cof[r, 1] = ra[p, 2] * ra[q, 0] - ra[p, 0] * ra[q, 2]
        cof[r, 2] = ra[p, 0] * ra[q, 1] - ra[p, 1] * ra[q, 0]
    det = ra[i, 0] * cof[0, 0] + ra[i, 1] * cof[0, 1] + ra[i, 2] * cof[0, 2]
    if not abs(det) > tiny:
        return False
    for d in range(3):
        w[d] = (cof[0, d] * rb[i] + cof[1, d] * rb[i2] + cof[2, d] * rb[i3]) / det
    for r in range(3):
        lam = (cof[r, 0] * (w[0] - c0[0]) + cof[r, 1] * (w[1] - c0[1]) + cof[r, 2] * (w[2] - c0[2])) / det
        if not lam >= -tol:
            return False
    return True


def compiled_maximin(worlds: NDArray[np.intp], a_hat: NDArray[np.float64], b_hat: NDArray[np.float64],
                     obstacle_mask: NDArray[np.bool_], wall_mask: NDArray[np.bool_], consts: NDArray[np.void],
                     u: NDArray[np.float64], kind: NDArray[np.intp]) -> None:
    """The maximin fallback of the listed worlds, compiled, written into ``u`` (N, 2) and ``kind`` (N,).

    Args:
        worlds: Indices of the worlds whose QP is infeasible.
        a_hat: Normalised rows from :func:`filter_kernel`, (N, M + W, 2).
        b_hat: Their right-hand sides, (N, M + W).
        obstacle_mask: Real obstacle rows (N, M).
        wall_mask: Real wall rows (N, W).
        consts: The :func:`~cbf_gym.control.kernel_consts.filter_consts` record.
        u: Executed inputs (N, 2), overwritten at ``worlds``.
        kind: Fallback codes (N,) (``MAXIMIN`` = 1, ``BRAKE`` = 2), overwritten at ``worlds``.
    """
    codes = np.zeros(kind.shape[0], dtype=np.int64)
    _maximin(np.ascontiguousarray(worlds, dtype=np.int64), a_hat, b_hat, _bool(obstacle_mask), _bool(wall_mask),
             consts, u, codes)
    kind[worlds] = codes[worlds]
