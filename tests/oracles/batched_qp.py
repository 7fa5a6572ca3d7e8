"""A batched exact solver for the filter's small QPs (2 or 3 variables), vectorised over environments.

Every QP here is turned into a Euclidean projection of a point w₀ onto a polytope {w : â_k·w ≥ b̂_k} in
2 or 3 dimensions, which is solved exactly by *enumerating active sets* of at most d rows, in phases:

* phase 0: w₀ itself, if it satisfies every row;
* phase k = 1 … d: for each set S of k rows, the point where they are active (w = w₀ + Σ λ_i â_i,
  â_S·w = b̂_S) with its multipliers λ; a candidate that is primal feasible (every row, tolerance
  ``tol``) and dual feasible (λ ≥ −``tol``) satisfies the KKT conditions and is *the* optimum, since the
  problem is strictly convex. An environment leaves the enumeration at the first phase that finds its
  KKT point, so the common cases (one or two active rows) never pay for the larger sets.

An environment whose polytope is empty finds no KKT point in any phase and is reported infeasible. Each
phase works only on the environments still open, over their usable rows gathered into the fewest
columns (rows the box makes redundant are dropped by the caller), so its cost is C(K, k)·K per open
environment with K the largest row count among them. Pure numpy, no Python loop over environments or
rows.

:func:`solve_qp2` minimises ½uᵀPu + qᵀu over a 2-D box and rows (the pure filter, P = 2Q, and each piece
of the CLF QP); :func:`solve_filter_qp` is the whole QP of :mod:`cbf_gym.core.qp` (with or without the
relaxed CLF row, δ eliminated exactly); :func:`project` is the engine.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from cbf_gym.params import FEAS_TOL
from cbf_gym.params import TINY_PIVOT as _TINY
from cbf_gym.solvers.base import SolveStatus

__all__ = ["BatchedQPResult", "project", "solve_filter_qp", "solve_qp2"]

_FAR = 1e300  # a padded row's right-hand side (always satisfied, never a candidate)
_ALL = np.logical_and.reduce  # the ufunc reductions: .all()/.any() go through a Python wrapper first
_ANY = np.logical_or.reduce
_RECOMPACT = 16  # envs still open above which the rows are gathered again between phases


@dataclass(frozen=True)
class BatchedQPResult:
    """Outcome of N small QPs.

    Attributes:
        u: Optimal inputs (v [m/s], ω [rad/s]), shape (N, 2); NaN where not ``ok``.
        delta: CLF slack δ per env (0 without the CLF row), shape (N,); NaN where not ``ok``.
        ok: Solved (True) or infeasible (False), shape (N,).
    """

    u: NDArray[np.float64]
    delta: NDArray[np.float64]
    ok: NDArray[np.bool_]

    @property
    def status(self) -> NDArray[np.str_]:
        """``"solved"`` or ``"infeasible"`` per env (the values of :class:`SolveStatus`)."""
        return np.where(self.ok, SolveStatus.SOLVED.value, SolveStatus.INFEASIBLE.value)


@lru_cache(maxsize=256)
def _combos(n_rows: int, k: int) -> NDArray[np.intp]:
    """All k-subsets of ``range(n_rows)`` as an (C, k) index array (cached)."""
    combos = np.array(list(itertools.combinations(range(n_rows), k)), dtype=np.intp)
    return combos.reshape(-1, k)


def _compact(A: NDArray[np.float64], b: NDArray[np.float64], usable: NDArray[np.bool_], cols: NDArray[np.intp]
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.intp]]:
    """The usable rows of each env moved into the fewest leading columns (padding: zero row, b = −∞).

    ``cols`` maps the current columns to the caller's original rows; the gathered map is returned.
    """
    width = int(np.add.reduce(usable, axis=1).max(initial=0))
    if width == usable.shape[1]:
        return A, b, usable, cols
    order = (~usable).argsort(axis=1, kind="stable")[:, :width]
    env = np.arange(usable.shape[0])[:, None]
    keep = usable[env, order]
    A_c = A[env, order]
    b_c = b[env, order]
    A_c[~keep] = 0.0
    b_c[~keep] = -_FAR
    return A_c, b_c, keep, cols[env, order]


def _cross(x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """The cross product x × y over the last axis (3), without the axis shuffling of ``np.cross``."""
    out = np.empty_like(x)
    out[..., 0] = x[..., 1] * y[..., 2] - x[..., 2] * y[..., 1]
    out[..., 1] = x[..., 2] * y[..., 0] - x[..., 0] * y[..., 2]
    out[..., 2] = x[..., 0] * y[..., 1] - x[..., 1] * y[..., 0]
    return out


def _candidates(w0: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
                keep: NDArray[np.bool_], k: int
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Points and multipliers of every k-row active set: (n, C, d) points, (n, C, k) λ, (n, C) usable."""
    d = w0.shape[1]
    idx = _combos(A.shape[1], k)
    rows = A[:, idx]  # (n, C, k, d)
    bs = b[:, idx]
    rhs = bs - np.einsum("nckd,nd->nck", rows, w0)  # b_S − â_S·w₀
    ok = _ALL(keep[:, idx], axis=2)
    # divisions by a zero determinant give inf/NaN that ok masks (errstate is set by project)
    if k == 1:
        lam = rhs
        w = w0[:, None, :] + lam * rows[:, :, 0, :]
    elif k == 2:  # w − w₀ = λ₁â₁ + λ₂â₂ with â_S·(w − w₀) = rhs: the 2×2 Gram system
        a1, a2 = rows[:, :, 0, :], rows[:, :, 1, :]
        g = np.einsum("ncd,ncd->nc", a1, a2)
        gdet = 1.0 - g * g
        ok &= gdet > _TINY
        lam = np.stack(((rhs[..., 0] - g * rhs[..., 1]) / gdet, (rhs[..., 1] - g * rhs[..., 0]) / gdet), axis=-1)
        if d == 2:  # a vertex: solved from its rows alone (no cancellation against a large w₀)
            det = a1[..., 0] * a2[..., 1] - a1[..., 1] * a2[..., 0]
            w = np.stack(((bs[..., 0] * a2[..., 1] - bs[..., 1] * a1[..., 1]) / det,
                          (a1[..., 0] * bs[..., 1] - a2[..., 0] * bs[..., 0]) / det), axis=-1)
        else:
            w = w0[:, None, :] + lam[..., :1] * a1 + lam[..., 1:] * a2
    else:  # k == 3 == d: the vertex, A_S⁻¹ = [â₂×â₃, â₃×â₁, â₁×â₂]ᵀ / det (all three crosses in one pass)
        cof = _cross(rows[:, :, [1, 2, 0]], rows[:, :, [2, 0, 1]])  # (n, C, 3, d): row i is â_{i+1} × â_{i+2}
        det = np.einsum("ncd,ncd->nc", rows[:, :, 0], cof[:, :, 0])
        ok &= np.abs(det) > _TINY
        # a vertex: solved from its rows alone (no cancellation against a large w₀)
        w = np.einsum("nckd,nck->ncd", cof, bs) / det[..., None]
        lam = np.einsum("nckd,ncd->nck", cof, w - w0[:, None, :]) / det[..., None]
    return w, lam, ok


def project(w0: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
            valid: NDArray[np.bool_], tol: float = FEAS_TOL, phases: tuple[tuple[int, ...], ...] | None = None,
            want_active: bool = True) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.intp]]:
    """Euclidean projection of N points onto N polytopes {w : A_k·w ≥ b_k, k valid}, exactly.

    Args:
        w0: The points, shape (N, d), d ∈ {2, 3}.
        A: Row normals, shape (N, K, d) (any scale; rows are normalised here).
        b: Right-hand sides, shape (N, K).
        valid: Which rows exist, shape (N, K) (padding: ``False``).
        tol: Primal and dual feasibility tolerance [units of the normalised rows].
        phases: Which active-set sizes each phase enumerates (default one size per phase,
            ``((1,), (2,))`` or ``((1,), (2,), (3,))``); ``((1, 2, 3),)`` enumerates all at once, fewer
            numpy calls when the answer is usually a vertex (the maximin fallback).
        want_active: Report the active sets (else ``active`` is all −1; a few numpy calls fewer per phase).

    Returns:
        ``(w, feasible, active)``: the projections (N, d) (NaN where infeasible), whether each polytope is
        non-empty, and the rows of the active set that gave each answer, shape (N, d), −1 where unused
        (a KKT active set: it may leave out a degenerate row that is active too).

    Raises:
        ValueError: For inconsistent shapes or d ∉ {2, 3}.
    """
    w0 = np.asarray(w0, dtype=np.float64)
    n, d = w0.shape
    if d not in (2, 3) or A.shape[0] != n or A.shape[2] != d or b.shape != A.shape[:2] or valid.shape != b.shape:
        raise ValueError(f"project needs w0 (N, d), A (N, K, d), b and valid (N, K), d in (2, 3); got "
                         f"{w0.shape}, {A.shape}, {b.shape}, {valid.shape}")
    with np.errstate(divide="ignore", invalid="ignore"):
        return _project(w0, A, b, valid, tol, phases, want_active)


def _project(w0: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64], valid: NDArray[np.bool_],
             tol: float, phases: tuple[tuple[int, ...], ...] | None, want_active: bool
             ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.intp]]:
    n, d = w0.shape
    norm = np.sqrt(np.einsum("nkd,nkd->nk", A, A))
    usable = valid & (norm > _TINY)
    # A constant row (zero normal) is 0 ≥ b: it makes its polytope empty when b > tol, else says nothing.
    empty = _ANY(valid & ~usable & (b > tol), axis=1)
    scale = np.where(usable, 1.0 / np.where(usable, norm, 1.0), 0.0)
    A = A * scale[:, :, None]
    b = np.where(usable, b * scale, -_FAR)
    out = np.empty((n, d))
    out.fill(np.nan)
    feasible = np.zeros(n, dtype=bool)
    active = np.empty((n, d), dtype=np.intp)
    active.fill(-1)
    slack0 = np.einsum("nkd,nd->nk", A, w0) - b
    inside = ~empty & _ALL(slack0 >= -tol, axis=1)
    out[inside] = w0[inside]
    feasible[inside] = True
    open_ = np.nonzero(~inside & ~empty)[0]
    if open_.size == 0:
        return out, feasible, active
    cols = np.arange(A.shape[1])[None, :].repeat(open_.size, axis=0)
    A_c, b_c, keep, cols = _compact(A[open_], b[open_], usable[open_], cols)
    w0_o = w0[open_]
    if phases is None:
        phases = tuple((k,) for k in range(1, d + 1))
    for phase, sizes in enumerate(phases):
        sizes = tuple(k for k in sizes if k <= min(d, A_c.shape[1]))
        if open_.size == 0 or not sizes:
            break
        parts = [(_candidates(w0_o, A_c, b_c, keep, k), _combos(A_c.shape[1], k)) for k in sizes]
        if len(parts) == 1:
            (w, lam, ok), combos = parts[0]
        else:  # one pass over every size: pad λ with zeros and the index sets with −1 to d columns
            w = np.concatenate([p[0][0] for p in parts], axis=1)
            lam = np.concatenate([np.pad(p[0][1], ((0, 0), (0, 0), (0, d - p[0][1].shape[2]))) for p in parts], axis=1)
            ok = np.concatenate([p[0][2] for p in parts], axis=1)
            combos = np.concatenate([np.pad(p[1], ((0, 0), (0, d - p[1].shape[1])), constant_values=-1)
                                     for p in parts])
        kkt = ok & _ALL(lam >= -tol, axis=2)
        # primal feasibility (the K-fold check) only where the multipliers already are dual feasible
        env, cand = np.nonzero(kkt)
        slack = np.einsum("mkd,md->mk", A_c[env], w[env, cand]) - b_c[env]
        kkt[env, cand] = _ALL(slack >= -tol, axis=1)
        dw = w - w0_o[:, None, :]
        dist = np.where(kkt, np.einsum("ncd,ncd->nc", dw, dw), np.inf)
        best = dist.argmin(axis=1)
        found = kkt[np.arange(open_.size), best]
        hit = open_[found]
        out[hit] = w[found, best[found]]
        feasible[hit] = True
        if want_active:
            chosen = combos[best[found]]
            picked = cols[found][np.arange(hit.size)[:, None], np.maximum(chosen, 0)]
            active[hit, :chosen.shape[1]] = np.where(chosen >= 0, picked, -1)
        rest = ~found
        open_, w0_o, A_c, b_c, keep, cols = (x[rest] for x in (open_, w0_o, A_c, b_c, keep, cols))
        if open_.size > _RECOMPACT and phase + 1 < len(phases):
            # fewer envs, maybe fewer rows: gather again so the next phase's C(K, k+1) stays small
            A_c, b_c, keep, cols = _compact(A_c, b_c, keep, cols)
    return out, feasible, active


_BOX_NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def _cholesky2(P: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Lower Cholesky factor entries (l11, l21, l22) of 2×2 SPD matrices, shape (..., 2, 2)."""
    l11 = np.sqrt(P[..., 0, 0])
    l21 = P[..., 1, 0] / l11
    l22 = np.sqrt(P[..., 1, 1] - l21 * l21)
    return l11, l21, l22


def solve_qp2(P: NDArray[np.float64], q: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
              valid: NDArray[np.bool_], lo: NDArray[np.float64], hi: NDArray[np.float64],
              tol: float = FEAS_TOL, polish: bool = True) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """N QPs  min ½uᵀPu + qᵀu  s.t.  A u ≥ b (valid rows), lo ≤ u ≤ hi, in two variables, exactly.

    With P = LLᵀ and w = Lᵀu the problem is the projection of w₀ = −L⁻¹q onto the rows L⁻¹a·w ≥ b.

    Args:
        P: Hessians, (2, 2) shared or (N, 2, 2), symmetric positive definite.
        q: Linear costs, (N, 2).
        A: Rows, (N, K, 2).
        b: Right-hand sides, (N, K).
        valid: Which rows exist, (N, K).
        lo: Lower input bounds (2,) [m/s, rad/s].
        hi: Upper input bounds (2,) [m/s, rad/s].
        tol: Feasibility tolerance [row units].
        polish: Recompute each answer from its active set in the original coordinates (needed for a
            badly conditioned P; a well-conditioned shared P, the pure filter's 2Q, can skip it).

    Returns:
        ``(u, ok)``: minimisers (N, 2), clipped to the box (NaN where infeasible), and feasibility (N,).
    """
    n = q.shape[0]
    P = np.asarray(P, dtype=np.float64)
    l11, l21, l22 = _cholesky2(P)
    # L⁻¹ = [[1/l11, 0], [−l21/(l11 l22), 1/l22]], shared (2, 2) or per env (N, 2, 2)
    Linv = np.zeros((*np.shape(l11), 2, 2))
    Linv[..., 0, 0] = 1.0 / l11
    Linv[..., 1, 0] = -l21 / (l11 * l22)
    Linv[..., 1, 1] = 1.0 / l22
    k = A.shape[1]
    rows = np.empty((n, k + 4, 2))  # the barrier rows, then the box as four rows e·u ≥ b
    rows[:, :k] = A
    rows[:, k:] = _BOX_NORMALS
    rhs = np.empty((n, k + 4))
    rhs[:, :k] = b
    rhs[:, k:] = (lo[0], -hi[0], lo[1], -hi[1])
    used = np.ones((n, k + 4), dtype=bool)
    used[:, :k] = valid
    if Linv.ndim == 2:  # rows in w = Lᵀu: a·u = (L⁻¹a)·w; w₀ = −L⁻¹q
        rows_w = rows @ Linv.T
        w0 = -(q @ Linv.T)
    else:
        rows_w = np.einsum("nij,nkj->nki", Linv, rows)
        w0 = -np.einsum("nij,nj->ni", Linv, q)
    w, ok, active = project(w0, rows_w, rhs, used, tol, want_active=polish)
    if polish:
        u = _polish(P, q, rows, rhs, active, ok)
    elif Linv.ndim == 2:  # u = L⁻ᵀw
        u = w @ Linv
    else:
        u = np.einsum("nji,nj->ni", Linv, w)
    u[ok] = np.minimum(np.maximum(u[ok], lo), hi)
    return u, ok


def _polish(P: NDArray[np.float64], q: NDArray[np.float64], rows: NDArray[np.float64], rhs: NDArray[np.float64],
            active: NDArray[np.intp], ok: NDArray[np.bool_]) -> NDArray[np.float64]:
    """The optimum recomputed in the original coordinates from its active set (0, 1 or 2 rows).

    The projection picks the active set; its point is then solved from the original rows, so that a
    badly conditioned P (the CLF piece with p = 1000) does not pass through the change of variables: a
    vertex depends on its two rows only, one active row on P⁻¹ (2×2, closed form).
    """
    n = q.shape[0]
    P = np.broadcast_to(P, (n, 2, 2))
    det = P[:, 0, 0] * P[:, 1, 1] - P[:, 0, 1] * P[:, 1, 0]
    Pinv = np.stack((np.stack((P[:, 1, 1], -P[:, 0, 1]), -1), np.stack((-P[:, 1, 0], P[:, 0, 0]), -1)), 1)
    Pinv = Pinv / det[:, None, None]
    u = -np.einsum("nij,nj->ni", Pinv, q)  # the unconstrained minimiser
    n_act = (active >= 0).sum(axis=1)
    one = np.flatnonzero(ok & (n_act == 1))
    if one.size:
        a = rows[one, active[one, 0]]
        beta = rhs[one, active[one, 0]]
        pa = np.einsum("nij,nj->ni", Pinv[one], a)
        u[one] += pa * ((beta - np.einsum("ni,ni->n", a, u[one])) / np.einsum("ni,ni->n", a, pa))[:, None]
    two = np.flatnonzero(ok & (n_act == 2))
    if two.size:
        a1, a2 = rows[two, active[two, 0]], rows[two, active[two, 1]]
        b1, b2 = rhs[two, active[two, 0]], rhs[two, active[two, 1]]
        dd = a1[:, 0] * a2[:, 1] - a1[:, 1] * a2[:, 0]
        u[two, 0] = (b1 * a2[:, 1] - b2 * a1[:, 1]) / dd
        u[two, 1] = (a1[:, 0] * b2 - a2[:, 0] * b1) / dd
    u[~ok] = np.nan
    return u


def solve_filter_qp(u_ref: NDArray[np.float64], A: NDArray[np.float64], b: NDArray[np.float64],
                    valid: NDArray[np.bool_], Q: NDArray[np.float64], lo: NDArray[np.float64],
                    hi: NDArray[np.float64], *, H: NDArray[np.float64] | None = None,
                    clf: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
                    slack_weight: float = 1000.0, tol: float = FEAS_TOL) -> BatchedQPResult:
    """The QP of :class:`cbf_gym.core.qp.QPAssembler`, batched: the pure filter or the relaxed-CLF QP.

    Without ``clf``: min (u − u_ref)ᵀQ(u − u_ref) s.t. rows and box. With ``clf = (g, c)``
    (g = L_gV (N, 2), c = −L_fV − γV (N,)) and ``H``: min ½uᵀHu + (u − u_ref)ᵀQ(u − u_ref) + pδ² s.t.
    g·u − δ ≤ c, rows and box. δ is eliminated exactly: δ* = max(0, g·u − c), so the objective is
    F_A = ½uᵀ(H + 2Q)u − 2(Qu_ref)·u on {g·u ≤ c} and F_B = F_A + p(g·u − c)² on {g·u ≥ c}; each piece is a
    2-variable QP with one extra row, and the answer is the cheaper of the two (F is continuous, so the
    pieces agree on the seam).

    Args:
        u_ref: The tracked controls (N, 2) [m/s, rad/s].
        A: Barrier rows â (N, K, 2) (normalised or not).
        b: Barrier right-hand sides b̂ (N, K).
        valid: Rows in use (N, K); box-redundant and padded rows ``False``.
        Q: Tracking weight (2, 2), SPD.
        lo: Lower input bounds (2,).
        hi: Upper input bounds (2,).
        H: Effort weight (2, 2) (with ``clf``; default zero).
        clf: ``(L_gV, −L_fV − γV)`` per env, or ``None`` for the pure filter.
        slack_weight: p, the weight of δ².
        tol: Feasibility tolerance [row units].

    Returns:
        The :class:`BatchedQPResult`.
    """
    u_ref = np.asarray(u_ref, dtype=np.float64)
    n = u_ref.shape[0]
    Q = np.asarray(Q, dtype=np.float64)
    q = -2.0 * u_ref @ Q.T
    if clf is None:
        u, ok = solve_qp2(2.0 * Q, q, A, b, valid, lo, hi, tol, polish=False)
        return BatchedQPResult(u, np.where(ok, 0.0, np.nan), ok)
    g = np.asarray(clf[0], dtype=np.float64).reshape(n, 2)
    c = np.asarray(clf[1], dtype=np.float64).reshape(n)
    P_a = 2.0 * Q + (np.zeros((2, 2)) if H is None else np.asarray(H, dtype=np.float64))
    p = float(slack_weight)
    # piece A: δ = 0 and −g·u ≥ −c
    A_a = np.concatenate((A, -g[:, None, :]), axis=1)
    b_a = np.concatenate((b, -c[:, None]), axis=1)
    V = np.concatenate((valid, np.ones((n, 1), dtype=bool)), axis=1)
    u_a, ok_a = solve_qp2(P_a, q, A_a, b_a, V, lo, hi, tol)
    # piece B: δ = g·u − c ≥ 0, objective F_A + p(g·u − c)²
    P_b = P_a + 2.0 * p * g[:, :, None] * g[:, None, :]
    q_b = q - 2.0 * p * c[:, None] * g
    A_b = np.concatenate((A, g[:, None, :]), axis=1)
    b_b = np.concatenate((b, c[:, None]), axis=1)
    u_b, ok_b = solve_qp2(P_b, q_b, A_b, b_b, V, lo, hi, tol)

    def cost(u: NDArray[np.float64]) -> NDArray[np.float64]:
        quad = 0.5 * np.einsum("ni,ij,nj->n", u, P_a, u) + np.einsum("ni,ni->n", q, u)
        excess = np.maximum(np.einsum("ni,ni->n", g, u) - c, 0.0)
        return quad + p * excess * excess

    with np.errstate(invalid="ignore"):
        f_a = np.where(ok_a, cost(u_a), np.inf)
        f_b = np.where(ok_b, cost(u_b), np.inf)
    take_b = f_b < f_a
    u = np.where(take_b[:, None], u_b, u_a)
    ok = ok_a | ok_b
    with np.errstate(invalid="ignore"):
        delta = np.where(ok, np.maximum(np.einsum("ni,ni->n", g, u) - c, 0.0), np.nan)
    u[~ok] = np.nan
    return BatchedQPResult(u, delta, ok)
