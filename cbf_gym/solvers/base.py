"""Back-end-independent solver types: the status, the result object, the interface, the answer check.

A result whose status is not :attr:`SolveStatus.SOLVED` carries ``u = NaN``: the raw iterate of a
failed solve (OSQP returns a finite ≈2e9 vector on an infeasible QP) never leaves a back end. Every
"solved" answer is checked against the constraints by :func:`finish`; one that violates them by more
than the feasibility tolerance is downgraded to :attr:`SolveStatus.INACCURATE`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from cbf_gym.core.qp import QPProblem
from cbf_gym.params import ACTIVE_TOL

__all__ = ["ACTIVE_TOL", "NAN2", "QPResult", "QPSolver", "SolveStatus", "finish", "used_rows"]

NAN2 = np.array([np.nan, np.nan])
NAN2.setflags(write=False)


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


def used_rows(problem: QPProblem) -> NDArray[np.intp]:
    """Rows with at least one finite bound (the only ones that constrain z)."""
    return np.flatnonzero(np.isfinite(problem.l) | np.isfinite(problem.u))


def finish(
    problem: QPProblem,
    z: NDArray[np.float64] | None,
    status: SolveStatus,
    iterations: int,
    solve_time: float,
    feasibility_tol: float,
    objective: float | None = None,
    used: NDArray[np.intp] | None = None,
) -> QPResult:
    """Validate a back end's answer and package it (a hot path: only the rows in use are checked)."""
    h = problem.barrier_values
    if status is SolveStatus.SOLVED and (z is None or not np.isfinite(z).all()):
        status = SolveStatus.FAILED
    if status is not SolveStatus.SOLVED or z is None:
        return QPResult(NAN2, float("nan"), status, (), h, iterations, solve_time)
    if used is None:
        used = used_rows(problem)
    Az = problem.A[used] @ z
    lo, hi = problem.l[used], problem.u[used]
    violation = max(0.0, float((lo - Az).max(initial=0.0)), float((Az - hi).max(initial=0.0)))
    if violation > feasibility_tol:
        return QPResult(NAN2, float("nan"), SolveStatus.INACCURATE, (), h, iterations, solve_time,
                        violation=violation)
    first = problem.layout.barrier_rows.start
    is_barrier = (used >= first) & (used < first + problem.n_barriers)
    active = tuple((used[is_barrier & (Az - lo <= ACTIVE_TOL)] - first).tolist())
    # Clip the input to its box: removes round-off overshoot (≤ feasibility_tol) of iterative solvers.
    box = problem.layout.box_rows
    u_opt = np.minimum(np.maximum(z[:2], problem.l[box]), problem.u[box])
    return QPResult(
        u=u_opt,
        delta=float(z[2]),
        status=status,
        active=active,
        h=h,
        iterations=iterations,
        solve_time=solve_time,
        objective=problem.objective(z) if objective is None else float(objective),
        violation=violation,
    )
