"""QP solver back ends behind one interface: daqp (default), OSQP, and an exact reference.

Every back end takes a :class:`~cbf_gym.core.qp.QPProblem` and returns a :class:`QPResult`. A result whose
status is not :attr:`SolveStatus.SOLVED` carries ``u = NaN``: the raw iterate of a failed solve (OSQP
returns a finite ≈2e9 vector on an infeasible QP) never leaves this module. Every "solved" answer is
checked against the constraints; one that violates them by more than ``feasibility_tol`` is
downgraded to :attr:`SolveStatus.INACCURATE`.

* :class:`DAQPSolver` — daqp's dense dual active-set method, called directly. Exact (an active-set
  method solves the KKT system of the optimal active set) and the fastest here; the default.
* :class:`OSQPSolver` — OSQP 1.x, set up once on the fixed sparsity pattern, then only updated and
  warm-started; tight tolerances plus polishing make its answers exact to ~1e-9.
* :class:`ReferenceSolver` — enumerates active sets of the 3-variable QP (tests only; in
  :mod:`cbf_gym.solvers.reference`, re-exported here). The result types live in :mod:`cbf_gym.solvers.base`.
"""

from __future__ import annotations

import importlib
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.core.qp import QPProblem
from cbf_gym.params import SolverParams
from cbf_gym.solvers.base import ACTIVE_TOL, NAN2, QPResult, QPSolver, SolveStatus, finish
from cbf_gym.solvers.reference import ReferenceSolver

__all__ = [
    "DAQPSolver",
    "OSQPSolver",
    "QPResult",
    "QPSolver",
    "ReferenceSolver",
    "SolveStatus",
    "make_solver",
]

_ROW0 = np.zeros(1, dtype=np.intp)
_DAQP_STATUS = {
    1: SolveStatus.SOLVED,  # optimal
    2: SolveStatus.SOLVED,  # soft optimal
    -1: SolveStatus.INFEASIBLE,
    -2: SolveStatus.MAX_ITER,  # cycling
    -3: SolveStatus.FAILED,  # unbounded
    -4: SolveStatus.MAX_ITER,  # iteration limit
}


def _osqp() -> Any:
    """The ``osqp`` module, imported on first use (with scipy it adds ~15 MB to ``import cbf_gym``)."""
    return importlib.import_module("osqp")


def _sparse() -> Any:
    """``scipy.sparse``, imported on first use."""
    return importlib.import_module("scipy.sparse")


class DAQPSolver:
    """daqp (dense dual active-set) called directly; exact and fast for this small QP.

    The input box goes in as daqp's simple bounds, and only the rows in use (the CLF row when
    enabled, barrier rows with a finite bound) as general constraints.

    Args:
        params: Iteration limit and feasibility tolerance.
    """

    name = "daqp"

    def __init__(self, params: SolverParams | None = None) -> None:
        self.params = params or SolverParams(backend="daqp")
        self._primal_tol = min(1e-9, self.params.feasibility_tol)
        self._senses: dict[tuple[int, bool, bool], NDArray[np.intc]] = {}
        self._lo = np.full(64, -np.inf)  # reused bound buffers; index 2 (δ) stays unbounded
        self._hi = np.full(64, np.inf)

    def reset(self) -> None:
        """Nothing to forget: each solve starts from the empty active set."""

    def solve(self, problem: QPProblem) -> QPResult:
        """Solve ``problem`` exactly; see :class:`QPResult`."""
        t0 = time.perf_counter()
        l, u = problem.l, problem.u
        n = problem.n_barriers
        rows = np.flatnonzero(l[1:1 + n] > -np.inf)
        rows += 1
        if u[0] < np.inf:
            rows = np.concatenate((_ROW0, rows))
        G = problem.A.take(rows, axis=0)
        m = rows.shape[0]
        box = problem.layout.box_rows
        size = 3 + m
        if self._lo.shape[0] < size:
            self._lo, self._hi = np.full(2 * size, -np.inf), np.full(2 * size, np.inf)
        lo, hi = self._lo[:size], self._hi[:size]
        lo[:2] = l[box]
        hi[:2] = u[box]
        lo[3:] = l.take(rows)
        hi[3:] = u.take(rows)
        sense = self._sense(size, lo[:2] == hi[:2])
        z, fval, flag, info = importlib.import_module("daqp").solve(  # imported on use: import cbf_gym stays light
           problem.P, problem.q, G, hi, lo, sense, iter_limit=self.params.max_iter,
                                         primal_tol=self._primal_tol)
        status = _DAQP_STATUS.get(int(flag), SolveStatus.FAILED)
        elapsed = time.perf_counter() - t0
        h = problem.barrier_values
        if status is not SolveStatus.SOLVED or not np.isfinite(z).all():
            if status is SolveStatus.SOLVED:
                status = SolveStatus.FAILED
            return QPResult(NAN2, float("nan"), status, (), h, int(info["iterations"]), elapsed)
        Gz = G @ z
        violation = max(0.0, float((lo[3:] - Gz).max(initial=0.0)), float((Gz - hi[3:]).max(initial=0.0)),
                        float((lo[:2] - z[:2]).max()), float((z[:2] - hi[:2]).max()))
        if violation > self.params.feasibility_tol:
            return QPResult(NAN2, float("nan"), SolveStatus.INACCURATE, (), h, int(info["iterations"]), elapsed,
                            violation=violation)
        is_active = Gz - lo[3:] <= ACTIVE_TOL
        if m and rows[0] == 0:
            is_active[0] = False
        active = tuple((rows[is_active] - 1).tolist())
        u_opt = np.minimum(np.maximum(z[:2], lo[:2]), hi[:2])
        return QPResult(u_opt, float(z[2]), status, active, h, int(info["iterations"]), elapsed,
                        float(fval), violation)

    def _sense(self, size: int, fixed: NDArray[np.bool_]) -> NDArray[np.intc]:
        """Constraint types for daqp: 5 (equality) for a fixed input, else 0; cached per size."""
        key = (size, bool(fixed[0]), bool(fixed[1]))
        sense = self._senses.get(key)
        if sense is None:
            sense = np.zeros(size, dtype=np.intc)
            sense[:2][fixed] = 5
            self._senses[key] = sense
        return sense


def _independent_rows(A: NDArray[np.float64], idx: NDArray[np.intp], weight: NDArray[np.float64]) -> NDArray[np.intp]:
    """A linearly independent subset of rows ``idx`` of ``A`` (at most 3), largest ``weight`` first."""
    order = idx[np.argsort(-weight, kind="stable")]
    chosen: list[int] = []
    for i in order:
        if np.linalg.matrix_rank(A[[*chosen, i]], tol=1e-9) == len(chosen) + 1:
            chosen.append(int(i))
        if len(chosen) == 3:
            break
    return np.array(sorted(chosen), dtype=np.intp)


def _kkt_point(problem: QPProblem, idx: NDArray[np.intp], lower: NDArray[np.bool_]) -> NDArray[np.float64] | None:
    """The exact optimum for active set ``idx`` if it is primal and dual feasible, else ``None``."""
    bounds = np.where(lower[idx], problem.l[idx], problem.u[idx])
    M = problem.A[idx]
    k = idx.shape[0]
    K = np.zeros((3 + k, 3 + k))
    K[:3, :3] = problem.P
    K[:3, 3:] = M.T
    K[3:, :3] = M
    try:
        sol = np.linalg.solve(K, np.concatenate((-problem.q, bounds)))
    except np.linalg.LinAlgError:
        return None
    zp, lam = sol[:3], sol[3:]
    signs = np.where(lower[idx], -1.0, 1.0)
    equality = problem.l[idx] == problem.u[idx]
    if np.any((lam * signs < -1e-9) & ~equality) or problem.violation(zp) > 1e-9:
        return None
    return zp


def _polish(problem: QPProblem, z: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Exact active-set refinement of an ADMM answer (OSQP's own polishing, done in numpy).

    The rows whose dual ``y`` is non-zero are taken as active at the bound its sign names
    (OSQP's convention: y < 0 at a lower bound, y > 0 at an upper bound); the KKT system of that
    active set is solved exactly. The result is accepted only if it is primal feasible and its
    multipliers keep their signs, i.e. it is the QP's exact optimum; otherwise ``None``. Linearly
    dependent active rows (duplicate obstacles) are thinned to an independent subset first.
    """
    tol = 1e-7 * max(1.0, float(np.abs(y).max(initial=0.0)))
    lower = (y < -tol) & np.isfinite(problem.l)
    upper = (y > tol) & np.isfinite(problem.u) & ~lower
    idx = np.flatnonzero(lower | upper)
    if idx.shape[0] <= 3:
        zp = _kkt_point(problem, idx, lower)
        if zp is not None:
            return zp
    if idx.shape[0] <= 1:
        return None
    return _kkt_point(problem, _independent_rows(problem.A, idx, np.abs(y[idx])), lower)


class OSQPSolver:
    """OSQP 1.x set up once on the layout's fixed pattern, then updated and warm-started.

    Args:
        params: Tolerances, polishing and iteration limit.

    Notes:
        ``raise_error=False`` is passed explicitly and :class:`osqp.SolverStatus` is mapped to
        :class:`SolveStatus`; max-iterations and "solved inaccurate" are failures. Unused rows keep
        l = −inf, u = +inf so the pattern never changes. The OSQP object does not pickle: the
        solver drops it in ``__getstate__`` and rebuilds it on the next solve.
    """

    name = "osqp"

    def __init__(self, params: SolverParams | None = None) -> None:
        self.params = params or SolverParams(backend="osqp")
        self._solver: object | None = None
        self._key: tuple[int, bytes] | None = None
        self._index: tuple[NDArray[np.intp], NDArray[np.intp]] | None = None

    def __getstate__(self) -> dict[str, object]:
        state = self.__dict__.copy()
        state["_solver"] = None
        state["_key"] = None
        return state

    def reset(self) -> None:
        """Drop the warm start (the next solve sets OSQP up afresh)."""
        self._solver = None
        self._key = None

    def _setup(self, problem: QPProblem) -> None:
        sp = _sparse()
        rows, cols = problem.layout.csc_index()
        self._index = (rows, cols)
        m = problem.layout.n_rows
        A = sp.csc_matrix((np.ones(rows.shape[0]), (rows, cols)), shape=(m, 3))
        A.data[:] = problem.A[rows, cols]
        Pu = sp.csc_matrix(np.triu(problem.P))  # P is fixed per assembler: never updated
        solver = _osqp().OSQP()
        p = self.params
        solver.setup(
            Pu, problem.q.copy(), A, problem.l.copy(), problem.u.copy(),
            eps_abs=p.eps_abs, eps_rel=p.eps_rel, max_iter=p.max_iter,
            polishing=False, warm_starting=True, verbose=False,
            eps_prim_inf=1e-7, eps_dual_inf=1e-7,
        )
        self._solver = solver
        self._key = (problem.layout.n_rows, problem.P.tobytes())

    def solve(self, problem: QPProblem) -> QPResult:
        """Update (or set up) OSQP with ``problem`` and solve; see :class:`QPResult`."""
        t0 = time.perf_counter()
        key = (problem.layout.n_rows, problem.P.tobytes())
        if self._solver is None or self._key != key:
            self._setup(problem)
        else:
            rows, cols = self._index  # type: ignore[misc]
            self._solver.update(  # type: ignore[attr-defined]
                q=problem.q, Ax=problem.A[rows, cols], l=problem.l, u=problem.u
            )
        res = self._solver.solve(raise_error=False)  # type: ignore[attr-defined]
        S = _osqp().SolverStatus
        raw = res.info.status_val
        if raw == S.OSQP_SOLVED:
            status = SolveStatus.SOLVED
        elif raw in (S.OSQP_PRIMAL_INFEASIBLE, S.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            status = SolveStatus.INFEASIBLE
        elif raw in (S.OSQP_MAX_ITER_REACHED, S.OSQP_TIME_LIMIT_REACHED):
            status = SolveStatus.MAX_ITER
        elif raw == S.OSQP_SOLVED_INACCURATE:
            status = SolveStatus.INACCURATE
        else:
            status = SolveStatus.FAILED
        z = None if res.x is None else np.asarray(res.x, dtype=np.float64)
        polish = self.params.polishing and status in (SolveStatus.SOLVED, SolveStatus.INACCURATE)
        if polish and z is not None and res.y is not None:
            polished = _polish(problem, z, np.asarray(res.y, dtype=np.float64))
            if polished is not None:
                z, status = polished, SolveStatus.SOLVED
        elapsed = time.perf_counter() - t0
        if status is not SolveStatus.SOLVED:
            # A failed solve leaves garbage (≈2e9) in the warm start: start the next one clean.
            self.reset()
        return finish(problem, z, status, int(res.info.iter), elapsed, self.params.feasibility_tol)


def make_solver(params: SolverParams) -> QPSolver:
    """Build the back end named by ``params.backend``.

    Args:
        params: Solver settings.

    Returns:
        A fresh :class:`DAQPSolver` or :class:`OSQPSolver`.
    """
    if params.backend == "daqp":
        return DAQPSolver(params)
    if params.backend == "osqp":
        return OSQPSolver(params)
    raise ValueError(f"SolverParams.backend must be 'daqp' or 'osqp', got {params.backend!r}")
