"""QP solver back ends behind one interface: daqp (default), OSQP, and an exact reference.

Every back end takes a :class:`~cbf_gym.qp.QPProblem` and returns a :class:`QPResult`. A result whose
status is not :attr:`SolveStatus.SOLVED` carries ``u = NaN``: the raw iterate of a failed solve (OSQP
returns a finite ≈2e9 vector on an infeasible QP) never leaves this module. Every "solved" answer is
checked against the constraints; one that violates them by more than ``feasibility_tol`` is
downgraded to :attr:`SolveStatus.INACCURATE`.

* :class:`DAQPSolver` — daqp's dense dual active-set method, called directly. Exact (an active-set
  method solves the KKT system of the optimal active set) and the fastest here; the default.
* :class:`OSQPSolver` — OSQP 1.x, set up once on the fixed sparsity pattern, then only updated and
  warm-started; tight tolerances plus polishing make its answers exact to ~1e-9.
* :class:`ReferenceSolver` — enumerates active sets of the 3-variable QP (tests only).
"""

from __future__ import annotations

import enum
import itertools
import time
from dataclasses import dataclass, field
from typing import Protocol

import daqp
import numpy as np
import osqp
import scipy.sparse as sp
from numpy.typing import NDArray

from cbf_gym.params import SolverParams
from cbf_gym.qp import QPProblem

__all__ = [
    "DAQPSolver",
    "OSQPSolver",
    "QPResult",
    "QPSolver",
    "ReferenceSolver",
    "SolveStatus",
    "make_solver",
]

_ACTIVE_TOL = 1e-6  # [row units] a barrier row within this of its bound counts as active
_NAN2 = np.array([np.nan, np.nan])
_NAN2.setflags(write=False)


class SolveStatus(str, enum.Enum):
    """Our own solver status, independent of the back end."""

    SOLVED = "solved"
    INFEASIBLE = "infeasible"
    MAX_ITER = "max_iter"
    INACCURATE = "inaccurate"
    FAILED = "failed"


@dataclass(frozen=True)
class QPResult:
    """Outcome of one QP solve.

    Attributes:
        u: Optimal control (v [m/s], ω [rad/s]); NaN unless ``status`` is SOLVED.
        delta: CLF slack δ (0 when the CLF row is disabled); NaN unless SOLVED.
        status: Back-end-independent status.
        active: Indices (into the barriers passed) of the active barrier rows.
        h: Barrier values of the problem [m² for circles, m for walls].
        iterations: Back-end iteration count.
        solve_time: Wall time of the back-end call, update included [s].
        objective: Optimal value of ½zᵀPz + qᵀz (NaN unless SOLVED).
        violation: Largest constraint violation of the returned point [row units].
    """

    u: NDArray[np.float64]
    delta: float
    status: SolveStatus
    active: tuple[int, ...]
    h: NDArray[np.float64]
    iterations: int
    solve_time: float
    objective: float = float("nan")
    violation: float = float("nan")

    @property
    def ok(self) -> bool:
        """True when the solve succeeded and ``u`` may be applied."""
        return self.status is SolveStatus.SOLVED


class QPSolver(Protocol):
    """What every back end provides."""

    name: str

    def solve(self, problem: QPProblem) -> QPResult:
        """Solve ``problem`` (its data may be overwritten afterwards)."""
        ...

    def reset(self) -> None:
        """Forget warm-start information (for example at an episode start)."""
        ...


def _finish(
    problem: QPProblem,
    z: NDArray[np.float64] | None,
    status: SolveStatus,
    iterations: int,
    solve_time: float,
    feasibility_tol: float,
) -> QPResult:
    """Validate a back end's answer and package it."""
    h = problem.barrier_values.copy()
    if status is SolveStatus.SOLVED and (z is None or not np.all(np.isfinite(z))):
        status = SolveStatus.FAILED
    violation = float("nan")
    if status is SolveStatus.SOLVED:
        assert z is not None
        violation = problem.violation(z)
        if violation > feasibility_tol:
            status = SolveStatus.INACCURATE
    if status is not SolveStatus.SOLVED or z is None:
        return QPResult(_NAN2, float("nan"), status, (), h, iterations, solve_time, violation=violation)
    n = problem.n_barriers
    rows = problem.layout.barrier_rows
    l_b = problem.l[rows][:n]
    slack = problem.A[rows][:n] @ z - l_b
    active = tuple(int(i) for i in np.flatnonzero(np.isfinite(l_b) & (slack <= _ACTIVE_TOL)))
    # Clip the input to its box: removes round-off overshoot (≤ feasibility_tol) of iterative solvers.
    box = problem.layout.box_rows
    u_opt = np.clip(z[:2], problem.l[box], problem.u[box])
    return QPResult(
        u=u_opt,
        delta=float(z[2]),
        status=status,
        active=active,
        h=h,
        iterations=iterations,
        solve_time=solve_time,
        objective=problem.objective(z),
        violation=violation,
    )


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

    def reset(self) -> None:
        """Nothing to forget: each solve starts from the empty active set."""

    def solve(self, problem: QPProblem) -> QPResult:
        """Solve ``problem`` exactly; see :class:`QPResult`."""
        lay = problem.layout
        box = lay.box_rows
        rows = lay.barrier_rows
        n = problem.n_barriers
        use = np.flatnonzero(np.isfinite(problem.l[rows][:n])) + rows.start
        if np.isfinite(problem.u[0]):
            use = np.concatenate(([0], use))
        A = np.ascontiguousarray(problem.A[use])
        lo = np.concatenate((problem.l[box], [-1e30], problem.l[use]))
        hi = np.concatenate((problem.u[box], [1e30], problem.u[use]))
        lo[~np.isfinite(lo)] = -1e30
        hi[~np.isfinite(hi)] = 1e30
        sense = np.zeros(lo.shape[0], dtype=np.intc)
        sense[lo == hi] = 5  # equality (a fixed input, as in the HOCBF baseline)
        t0 = time.perf_counter()
        z, _, flag, info = daqp.solve(
            problem.P, problem.q, A, hi, lo, sense,
            iter_limit=self.params.max_iter, primal_tol=min(1e-9, self.params.feasibility_tol),
        )
        elapsed = time.perf_counter() - t0
        if flag in (1, 2):  # optimal / soft-optimal
            status = SolveStatus.SOLVED
        elif flag == -1:
            status = SolveStatus.INFEASIBLE
        elif flag == -2:
            status = SolveStatus.MAX_ITER  # cycling
        elif flag == -3:
            status = SolveStatus.FAILED  # unbounded
        elif flag == -4:
            status = SolveStatus.MAX_ITER
        else:
            status = SolveStatus.FAILED
        return _finish(problem, np.asarray(z, dtype=np.float64), status, int(info["iterations"]),
                       elapsed, self.params.feasibility_tol)


def _polish(problem: QPProblem, z: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Exact active-set refinement of an ADMM answer (OSQP's own polishing, done in numpy).

    The rows whose dual ``y`` is non-zero are taken as active at the bound its sign names
    (OSQP's convention: y < 0 at a lower bound, y > 0 at an upper bound); the KKT system of that
    active set is solved exactly. The result is accepted only if it is primal feasible and its
    multipliers keep their signs, i.e. it is the QP's exact optimum; otherwise ``None``.
    """
    tol = 1e-7 * max(1.0, float(np.abs(y).max(initial=0.0)))
    lower = (y < -tol) & np.isfinite(problem.l)
    upper = (y > tol) & np.isfinite(problem.u) & ~lower
    idx = np.flatnonzero(lower | upper)
    if idx.shape[0] > 1:
        # Keep a linearly independent subset (duplicate obstacles give duplicate rows), strongest
        # multipliers first.
        idx = idx[np.argsort(-np.abs(y[idx]), kind="stable")]
        chosen: list[int] = []
        for i in idx:
            if np.linalg.matrix_rank(problem.A[[*chosen, i]], tol=1e-9) == len(chosen) + 1:
                chosen.append(int(i))
            if len(chosen) == 3:
                break
        idx = np.array(sorted(chosen), dtype=np.intp)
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
        rows, cols = problem.layout.csc_index()
        self._index = (rows, cols)
        m = problem.layout.n_rows
        A = sp.csc_matrix((np.ones(rows.shape[0]), (rows, cols)), shape=(m, 3))
        A.data[:] = problem.A[rows, cols]
        Pu = sp.csc_matrix(np.triu(problem.P))  # P is fixed per assembler: never updated
        solver = osqp.OSQP()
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
        S = osqp.SolverStatus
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
        return _finish(problem, z, status, int(res.info.iter), elapsed, self.params.feasibility_tol)


@dataclass
class ReferenceSolver:
    """Exact solution by enumerating active sets of up to three rows (3 variables).

    For a strictly convex QP the optimum solves the equality-constrained QP of its active set, and
    every other feasible candidate costs at least as much, so the cheapest feasible candidate over
    all active sets is the optimum. Exponential in the rows: for tests, not for control.

    Attributes:
        feasibility_tol: Tolerance for a candidate to count as feasible.
    """

    feasibility_tol: float = 1e-9
    name: str = field(default="reference", init=False)

    def reset(self) -> None:
        """Stateless."""

    def solve(self, problem: QPProblem) -> QPResult:
        """Solve ``problem`` exactly (or report it infeasible)."""
        t0 = time.perf_counter()
        A, l, u, P, q = problem.A, problem.l, problem.u, problem.P, problem.q
        bounds: list[tuple[int, float]] = []
        for i in range(A.shape[0]):
            for b in {l[i], u[i]}:
                if np.isfinite(b):
                    bounds.append((i, float(b)))
        equal = [i for i in range(A.shape[0]) if np.isfinite(l[i]) and l[i] == u[i]]
        best: NDArray[np.float64] | None = None
        best_val = np.inf
        for k in range(0, 4):
            for combo in itertools.combinations(bounds, k):
                idx = [c[0] for c in combo]
                if len(set(idx)) < k or not set(equal) <= set(idx):
                    continue
                M = A[idx]
                if k and np.linalg.matrix_rank(M) < k:
                    continue
                K = np.zeros((3 + k, 3 + k))
                K[:3, :3] = P
                K[:3, 3:] = M.T
                K[3:, :3] = M
                rhs = np.concatenate((-q, [c[1] for c in combo]))
                try:
                    sol = np.linalg.solve(K, rhs)
                except np.linalg.LinAlgError:
                    continue
                z = sol[:3]
                if problem.violation(z) <= self.feasibility_tol:
                    val = problem.objective(z)
                    if val < best_val - 1e-14:
                        best, best_val = z, val
        status = SolveStatus.SOLVED if best is not None else SolveStatus.INFEASIBLE
        return _finish(problem, best, status, 0, time.perf_counter() - t0, 10 * self.feasibility_tol + 1e-9)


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
