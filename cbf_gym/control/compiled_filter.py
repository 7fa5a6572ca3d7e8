"""The one-step filter of N worlds as one compiled loop (numba): barrier rows, tightening, the exact 2-variable QP.

:func:`onestep_kernel` per world: the barrier rows of obstacles and walls with the sampled-data tightening and row
normalisation, the box-redundancy test, the already-safe shortcut, and the exact 2-variable QP
min (u − u_ref)ᵀQ(u − u_ref) s.t. rows and box by active-set enumeration (the proposal; each single row; each pair
of rows; within a phase the nearest KKT point, first in enumeration order on ties: :func:`_solve2`) — or daqp's and
OSQP's answers to the *same* rows. With the paper's relaxed CLF row (``consts.clf``) the slack is eliminated exactly:
for the row δ ≥ g(u) = L_gV·u + γV with δ free, δ* = max(g(u), 0), and the 3-variable QP's optimum is the answer of
min f(u) + p·g(u)² (when g ≥ 0 there) or else of min f(u) s.t. g(u) ≤ 0 — two 2-variable projections in per-world
metrics. Worlds whose QP is infeasible are listed for the caller's maximin fallback
(:mod:`cbf_gym.control.compiled_fallback`). The rows and the CLF's terms are :mod:`cbf_gym.control.rows`' (the
ones :class:`~cbf_gym.CLFCBFQP` hands daqp and OSQP); the numpy oracle is ``tests/oracles/batched_filter.py``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cbf_gym.control.rows import clf_terms, world_rows

__all__ = ["filter_kernel", "onestep_kernel"]

F64 = NDArray[np.float64]
B = NDArray[np.bool_]


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _feasible(wa0: F64, wa1: F64, wb: F64, cnt: int, px: float, py: float, tol: float) -> bool:
    """Whether (px, py) satisfies the first ``cnt`` normalised rows ``a·u ≥ b`` to ``tol``."""
    for t in range(cnt):
        if wa0[t] * px + wa1[t] * py - wb[t] < -tol:
            return False
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def inverse_cholesky(m00: float, m01: float, m11: float) -> tuple[float, float, float]:
    """L⁻¹ = [[li00, 0], [li10, li11]] of the Cholesky factor of the SPD matrix M = LLᵀ = [[m00, m01], [m01, m11]]."""
    l11 = math.sqrt(m00)
    l21 = m01 / l11
    l22 = math.sqrt(m11 - l21 * l21)
    return 1.0 / l11, -l21 / (l11 * l22), 1.0 / l22


@njit(cache=True, nogil=True, error_model="numpy")  # not inlined: called at three places, compiled once
def _solve2(a_hat: F64, b_hat: F64, used: B, nr: int, lo0: float, hi0: float, lo1: float, hi1: float, li00: float,
            li10: float, li11: float, q0: float, q1: float, xa0: float, xa1: float, xb: float, extra: bool,
            tol: float, tiny: float, wa0: F64, wa1: F64, wb: F64) -> tuple[bool, float, float]:
    """The exact minimiser of ½uᵀMu + qᵀu over the used rows ``â·u ≥ b̂``, the box and an ``extra`` row.

    M = LLᵀ is given by L⁻¹ = [[li00, 0], [li10, li11]]; in w = Lᵀu the problem is the projection of
    w₀ = −L⁻¹q onto the rows (L⁻¹a)·w ≥ b, found by active-set enumeration (w₀; each single row; each pair of
    rows; within a phase the nearest KKT point, first in enumeration order on ties). ``wa0``/``wa1``/``wb`` are
    scratch of at least ``nr + 5`` rows.

    Returns:
        ``(found, v, ω)``: whether the rows admit a point, and u = L⁻ᵀw clipped to the box.
    """
    x0 = -q0 * li00
    y0 = -(q0 * li10 + q1 * li11)
    cnt = 0
    empty = False
    for j in range(nr + 5):
        if j < nr:
            if not used[j]:
                continue
            ra, rb, rr = a_hat[j, 0], a_hat[j, 1], b_hat[j]
        elif j == nr:
            ra, rb, rr = 1.0, 0.0, lo0
        elif j == nr + 1:
            ra, rb, rr = -1.0, 0.0, -hi0
        elif j == nr + 2:
            ra, rb, rr = 0.0, 1.0, lo1
        elif j == nr + 3:
            ra, rb, rr = 0.0, -1.0, -hi1
        else:
            if not extra:
                continue
            ra, rb, rr = xa0, xa1, xb
        ta = ra * li00
        tb = ra * li10 + rb * li11
        nrm = math.sqrt(ta * ta + tb * tb)
        if nrm > tiny:
            wa0[cnt] = ta * (1.0 / nrm)
            wa1[cnt] = tb * (1.0 / nrm)
            wb[cnt] = rr * (1.0 / nrm)
            cnt += 1
        elif rr > tol:
            empty = True
    found = False
    bx, by = math.nan, math.nan
    if not empty:
        if _feasible(wa0, wa1, wb, cnt, x0, y0, tol):
            bx, by, found = x0, y0, True
        else:  # phase 1: one active row
            best = math.inf
            for i in range(cnt):
                lam = wb[i] - (wa0[i] * x0 + wa1[i] * y0)
                if not lam >= -tol:
                    continue
                px = x0 + lam * wa0[i]
                py = y0 + lam * wa1[i]
                if _feasible(wa0, wa1, wb, cnt, px, py, tol):
                    dx, dy = px - x0, py - y0
                    d2 = dx * dx + dy * dy
                    if d2 < best:
                        best, bx, by, found = d2, px, py, True
            if not found:  # phase 2: vertices of two rows
                for i in range(cnt):
                    r1 = wb[i] - (wa0[i] * x0 + wa1[i] * y0)
                    for t2 in range(i + 1, cnt):
                        g = wa0[i] * wa0[t2] + wa1[i] * wa1[t2]
                        gdet = 1.0 - g * g
                        if not gdet > tiny:
                            continue
                        r2 = wb[t2] - (wa0[t2] * x0 + wa1[t2] * y0)
                        l1 = (r1 - g * r2) / gdet
                        l2 = (r2 - g * r1) / gdet
                        if not (l1 >= -tol and l2 >= -tol):
                            continue
                        det = wa0[i] * wa1[t2] - wa1[i] * wa0[t2]
                        px = (wb[i] * wa1[t2] - wb[t2] * wa1[i]) / det
                        py = (wa0[i] * wb[t2] - wa0[t2] * wb[i]) / det
                        if _feasible(wa0, wa1, wb, cnt, px, py, tol):
                            dx, dy = px - x0, py - y0
                            d2 = dx * dx + dy * dy
                            if d2 < best:
                                best, bx, by, found = d2, px, py, True
    if not found:
        return False, math.nan, math.nan
    ux = bx * li00 + by * li10  # u = L⁻ᵀ w
    uy = by * li11
    return True, min(max(ux, lo0), hi0), min(max(uy, lo1), hi1)


@njit(cache=True, nogil=True, error_model="numpy")
def onestep_kernel(robot: F64, goal: F64, positions: F64, velocities: F64, radii: F64, obstacle_mask: B,
                   wall_normals: F64, wall_offsets: F64, wall_mask: B, u_ref: F64, live: B, given: bool, given_u: F64,
                   given_ok: B, consts: NDArray[np.void], on_infeasible: int, u: F64, ok: B, shortcut: B, active: B,
                   min_h: F64, a_hat: F64, b_hat: F64, used: B, delta: F64, fallback: NDArray[np.int64],
                   bad: NDArray[np.int64]) -> int:
    """The one-step filter of N worlds in place: rows, exact QP (or the ``given`` answers), braking where asked.

    Inputs as :func:`filter_kernel` (``goal`` (N, 3) is read with the CLF row only); ``consts`` a
    :data:`~cbf_gym.control.kernel_consts.FILTER_CONSTS` record, whose ``clf`` adds the paper's relaxed CLF row and
    ½uᵀHu (its slack δ written into ``delta``, 0 without it, NaN where infeasible);
    ``given``: take ``given_u``/``given_ok`` (another back end's answers to the *same* rows: daqp, OSQP) instead of
    this exact QP; ``on_infeasible`` 0 (the caller falls back), 1 (brake) or 2 (the caller
    raises; a world being reset (``live`` False) gets any input). Outputs are written into ``u`` … ``used``;
    ``fallback`` gets 0 (none) or 2 (brake) here, 1 (maximin) from the caller's fallback.

    Returns:
        The number of worlds whose QP is infeasible and that need the caller's fallback (listed in ``bad``).
    """
    kc = consts[0]
    vmax, wmax, tol, tiny = kc.v_max, kc.omega_max, kc.feas_tol, kc.tiny
    smargin, atol = kc.shortcut_margin, kc.active_tol
    q00, q01, q10, q11 = kc.q00, kc.q01, kc.q10, kc.q11
    li00, li10, li11 = kc.li00, kc.li10, kc.li11  # L⁻¹ = [[li00, 0], [li10, li11]] of P = 2Q = LLᵀ
    clf, gamma, pw = kc.clf, kc.gamma, kc.slack_weight
    h00, h01, h11 = kc.h00, kc.h01, kc.h11
    n, m = radii.shape
    nw = wall_offsets.shape[1]
    nr = m + nw
    lo0, hi0, lo1, hi1 = -vmax, vmax, -wmax, wmax
    # per-world scratch: the raw row terms; the QP's rows in w = Lᵀu (barrier rows, the box, the CLF's), normalised
    terms = np.empty((nr, 5))
    wa0 = np.empty(nr + 5)
    wa1 = np.empty(nr + 5)
    wb = np.empty(nr + 5)
    for e in range(n):
        x, y, th = robot[e, 0], robot[e, 1], robot[e, 2]
        hmin = world_rows(kc, x, y, th, positions[e], velocities[e], radii[e], obstacle_mask[e], wall_normals[e],
                          wall_offsets[e], wall_mask[e], terms, a_hat[e], b_hat[e], used[e])
        v0, w0 = u_ref[e, 0], u_ref[e, 1]
        safe_ok = not clf and lo0 <= v0 <= hi0 and lo1 <= w0 <= hi1  # the CLF objective is not the proposal's
        for j in range(nr):
            active[e, j] = False
            real = obstacle_mask[e, j] if j < m else wall_mask[e, j - m]
            if safe_ok and real and not a_hat[e, j, 0] * v0 + a_hat[e, j, 1] * w0 - b_hat[e, j] >= smargin:
                safe_ok = False
        min_h[e] = hmin
        shortcut[e] = safe_ok
        delta[e] = 0.0
        if safe_ok:
            u[e, 0], u[e, 1] = v0, w0
            ok[e] = True
            continue
        q0 = -2.0 * v0 * q00 + -2.0 * w0 * q01  # q = −2 u_ref Qᵀ, the linear term of (u − u_ref)ᵀQ(u − u_ref)
        q1 = -2.0 * v0 * q10 + -2.0 * w0 * q11
        if not clf:
            found, ux, uy = _solve2(a_hat[e], b_hat[e], used[e], nr, lo0, hi0, lo1, hi1, li00, li10, li11, q0, q1,
                                    0.0, 0.0, 0.0, clf, tol, tiny, wa0, wa1, wb)  # typed flags: one compile
        else:
            # the CLF row δ ≥ g(u) = L_gV·u + γV with δ free: δ* = max(g(u), 0), so the QP is the smaller of two
            # exact 2-variable ones: with p·g(u)² in the objective (the answer if g ≥ 0 there), else with g(u) ≤ 0
            # as a row and δ = 0 (convex and C¹ in u: whichever KKT point is consistent is the optimum)
            V, lgv0, lgv1 = clf_terms(kc, x, y, th, goal[e, 0], goal[e, 1], goal[e, 2])
            gv = gamma * V  # L_fV = 0 (no drift) + γV
            m00, m01, m11 = h00 + 2.0 * q00, h01 + q01 + q10, h11 + 2.0 * q11  # Hessian of ½uᵀHu + (u − u_ref)ᵀQ(…)
            b00, b01, b11 = m00 + 2.0 * pw * lgv0 * lgv0, m01 + 2.0 * pw * lgv0 * lgv1, m11 + 2.0 * pw * lgv1 * lgv1
            b_li00, b_li10, b_li11 = inverse_cholesky(b00, b01, b11)
            found, ux, uy = _solve2(a_hat[e], b_hat[e], used[e], nr, lo0, hi0, lo1, hi1, b_li00, b_li10, b_li11,
                                    q0 + 2.0 * pw * gv * lgv0,
                                    q1 + 2.0 * pw * gv * lgv1, 0.0, 0.0, 0.0, not clf, tol, tiny, wa0, wa1, wb)
            g = lgv0 * ux + lgv1 * uy + gv
            if found and g < 0.0:  # the CLF holds with δ = 0 nearby: the optimum keeps g ≤ 0
                a_li00, a_li10, a_li11 = inverse_cholesky(m00, m01, m11)
                found, ux, uy = _solve2(a_hat[e], b_hat[e], used[e], nr, lo0, hi0, lo1, hi1, a_li00, a_li10,
                                        a_li11, q0, q1, -lgv0, -lgv1, gv, clf, tol, tiny, wa0, wa1, wb)
                g = 0.0
            delta[e] = max(g, 0.0)
        ok[e] = found
        if not found:
            u[e, 0], u[e, 1] = math.nan, math.nan
            delta[e] = math.nan
            continue
        u[e, 0], u[e, 1] = ux, uy
        for j in range(nr):
            if used[e, j] and a_hat[e, j, 0] * ux + a_hat[e, j, 1] * uy - b_hat[e, j] <= atol:
                active[e, j] = True
    nbad = 0
    for e in range(n):
        fallback[e] = 0
        if given:  # another back end's answer to the same rows
            u[e, 0], u[e, 1] = given_u[e, 0], given_u[e, 1]
            ok[e] = given_ok[e]
            shortcut[e] = False
            for j in range(nr):
                active[e, j] = ok[e] and used[e, j] and a_hat[e, j, 0] * u[e, 0] + a_hat[e, j, 1] * u[e, 1] \
                    - b_hat[e, j] <= atol
        if not ok[e]:
            if on_infeasible == 1 or (on_infeasible == 2 and not live[e]):  # brake; a world being reset: any input
                u[e, 0], u[e, 1] = 0.0, 0.0
                fallback[e] = 2 if on_infeasible == 1 else 0
            else:
                bad[nbad] = e
                nbad += 1
    return nbad


def _f64(x: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.ascontiguousarray(x, dtype=np.float64)


def _bool(x: NDArray[np.bool_]) -> NDArray[np.bool_]:
    return np.ascontiguousarray(x, dtype=np.bool_)


def filter_kernel(batch: object, u_ref: NDArray[np.float64],
                  consts: NDArray[np.void]) -> tuple[NDArray[np.float64], ...]:
    """The pure one-step filter of N worlds, compiled (see the module docstring).

    Args:
        batch: A :class:`cbf_gym.SafetyBatch` (or anything with its fields).
        u_ref: Physical proposals (N, 2) [m/s, rad/s].
        consts: The :func:`~cbf_gym.control.kernel_consts.filter_consts` record.

    Returns:
        ``(u (N, 2), ok (N,), shortcut (N,), active (N, R), min_h (N,), a_hat (N, R, 2), b_hat (N, R),
        used (N, R))`` with R = M + W rows (obstacles first): the executed inputs (NaN where the QP is
        infeasible), solved, already safe, active rows, smallest real barrier value, and the normalised rows
        â·u ≥ b̂ with the box-redundancy mask (for the caller's fallback).
    """
    u_ref = _f64(u_ref)
    radii = _f64(batch.obstacle_radii)
    offsets = _f64(batch.wall_offsets)
    if radii.ndim != 2 or offsets.ndim != 2:
        raise ValueError(f"obstacle_radii and wall_offsets must be (N, M) and (N, W), got {radii.shape}, "
                         f"{offsets.shape}")
    n, m = radii.shape
    w = offsets.shape[1]
    # the compiled loop does not check bounds: every shape is checked here, naming the field
    for name, shape in (("u_ref", (n, 2)), ("robot", (n, 3)), ("obstacle_positions", (n, m, 2)),
                        ("obstacle_velocities", (n, m, 2)), ("obstacle_mask", (n, m)), ("wall_normals", (n, w, 2)),
                        ("wall_offsets", (n, w)), ("wall_mask", (n, w))):
        got = u_ref.shape if name == "u_ref" else np.shape(getattr(batch, name))
        if got != shape:
            raise ValueError(f"{name} must have shape {shape} (N = {n}, M = {m}, W = {w}), got {got}")
    nr = m + w
    u = np.empty((n, 2))
    ok = np.empty(n, dtype=np.bool_)
    shortcut = np.empty(n, dtype=np.bool_)
    active = np.empty((n, nr), dtype=np.bool_)
    min_h = np.empty(n)
    a_hat = np.empty((n, nr, 2))
    b_hat = np.empty((n, nr))
    used = np.empty((n, nr), dtype=np.bool_)
    onestep_kernel(_f64(batch.robot), _f64(batch.goal), _f64(batch.obstacle_positions),
                   _f64(batch.obstacle_velocities), radii, _bool(batch.obstacle_mask), _f64(batch.wall_normals),
                   offsets, _bool(batch.wall_mask), u_ref, np.ones(n, dtype=np.bool_), False, u, ok, consts, 0, u,
                   ok, shortcut, active, min_h, a_hat, b_hat, used, np.empty(n), np.empty(n, dtype=np.int64),
                   np.empty(n, dtype=np.int64))
    return u, ok, shortcut, active, min_h, a_hat, b_hat, used
