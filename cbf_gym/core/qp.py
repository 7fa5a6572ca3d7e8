"""Assembly of the CLF-CBF-QP (the paper's eq. optimal_problem) in a fixed layout, pure numpy.

Decision variable ``z = (v [m/s], ω [rad/s], δ)``. The problem handed to a solver is

    min ½ zᵀ P z + qᵀ z   s.t.   l ≤ A z ≤ u

with ``P = blkdiag(H + 2Q, 2p)`` (or ``blkdiag(2Q, 2p)`` for the pure filter) and ``q = (−2Q·u_ref, 0)``,
so that ½zᵀPz + qᵀz equals ½uᵀHu + pδ² + (u − u_ref)ᵀQ(u − u_ref) up to a constant. Rows:

====================  =========================================================================
row 0                 CLF: L_gV·u − δ ≤ −L_fV − γV (disabled, l = −∞ and u = +∞, for the pure filter)
rows 1 … B            one barrier each: â_i·u ≥ b̂_i, the CBF condition scaled by 1/‖L_g h_i‖;
                      unused rows and rows that every u in the box satisfies get l = −∞, u = +∞
rows B+1, B+2         input box v ∈ [v_lo, v_hi], ω ∈ [ω_lo, ω_hi]
====================  =========================================================================

The sparsity pattern of A depends only on B (``max_barriers``), never on the data, so a sparse
solver can be set up once and then only updated. Barrier rows are normalised so that every row's
violation is measured in the same units (those of u) and the solver's tolerances mean the same on
every row; far-away obstacles, whose rows would be huge and inactive, are dropped by the box test.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cbf_gym.core.certificates import BarrierTerms
from cbf_gym.params import REDUNDANT_MARGIN, TINY_GRADIENT

__all__ = ["QPAssembler", "QPLayout", "QPProblem"]

INF = np.inf


@dataclass(frozen=True)
class QPLayout:
    """Row layout and fixed sparsity pattern of the QP for ``max_barriers`` barrier rows.

    Attributes:
        max_barriers: B, the number of barrier rows reserved.
    """

    max_barriers: int

    @property
    def n_vars(self) -> int:
        """Number of decision variables (v, ω, δ)."""
        return 3

    @property
    def n_rows(self) -> int:
        """Number of constraint rows: CLF, B barriers, 2 box rows."""
        return self.max_barriers + 3

    @property
    def clf_row(self) -> int:
        """Index of the CLF row."""
        return 0

    @property
    def barrier_rows(self) -> slice:
        """Slice of the barrier rows."""
        return slice(1, 1 + self.max_barriers)

    @property
    def box_rows(self) -> slice:
        """Slice of the two box rows (v, then ω)."""
        return slice(1 + self.max_barriers, 3 + self.max_barriers)

    def pattern(self) -> NDArray[np.bool_]:
        """Boolean (n_rows, 3) mask of the structurally non-zero entries of A."""
        mask = np.zeros((self.n_rows, 3), dtype=bool)
        mask[0, :] = True
        mask[self.barrier_rows, 0:2] = True
        mask[1 + self.max_barriers, 0] = True
        mask[2 + self.max_barriers, 1] = True
        return mask

    def csc_index(self) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """(rows, cols) of the pattern's entries in compressed-sparse-column order."""
        cols, rows = np.nonzero(self.pattern().T)
        return rows, cols


@dataclass
class QPProblem:
    """Dense float64 data of one QP instance (see the module docstring for the layout).

    Attributes:
        P: Hessian, (3, 3), symmetric positive definite.
        q: Linear cost, (3,).
        A: Constraint matrix, (n_rows, 3), zero outside the layout's pattern.
        l: Lower bounds, (n_rows,), −inf where absent.
        u: Upper bounds, (n_rows,), +inf where absent.
        layout: The fixed row layout.
        n_barriers: Number of barrier rows in use (the first ``n_barriers`` of the block).
        barrier_values: h_i of the barriers in use [m² for circles, m for walls].
    """

    P: NDArray[np.float64]
    q: NDArray[np.float64]
    A: NDArray[np.float64]
    l: NDArray[np.float64]
    u: NDArray[np.float64]
    layout: QPLayout
    n_barriers: int
    barrier_values: NDArray[np.float64]

    def objective(self, z: NDArray[np.float64]) -> float:
        """½zᵀPz + qᵀz."""
        return float(0.5 * z @ self.P @ z + self.q @ z)

    def violation(self, z: NDArray[np.float64]) -> float:
        """Largest constraint violation of ``z`` (0 when feasible) [units of the rows]."""
        Az = self.A @ z
        with np.errstate(invalid="ignore"):
            lo = np.where(np.isfinite(self.l), self.l - Az, 0.0)
            hi = np.where(np.isfinite(self.u), Az - self.u, 0.0)
        return float(max(0.0, lo.max(initial=0.0), hi.max(initial=0.0)))

    def copy(self) -> QPProblem:
        """A deep copy (assemblers reuse their buffers)."""
        return QPProblem(
            self.P.copy(), self.q.copy(), self.A.copy(), self.l.copy(), self.u.copy(),
            self.layout, self.n_barriers, self.barrier_values.copy(),
        )


class QPAssembler:
    """Fills one preallocated :class:`QPProblem` per call, in the fixed layout.

    Args:
        H: Effort weight (2, 2); pass ``None`` for the pure filter (no ½uᵀHu term).
        Q: Smoothing / proposal-tracking weight (2, 2), positive definite.
        slack_weight: p, the weight of δ².
        max_barriers: Barrier rows reserved (obstacles plus walls).

    Example:
        >>> import numpy as np
        >>> from cbf_gym.core.certificates import BarrierTerms
        >>> asm = QPAssembler(None, np.eye(2), 1000.0, max_barriers=4)
        >>> qp = asm.assemble(np.zeros(2), None, BarrierTerms.empty(), 1.5, -np.ones(2), np.ones(2))
        >>> qp.A.shape, qp.n_barriers
        ((7, 3), 0)
    """

    def __init__(
        self,
        H: NDArray[np.float64] | None,
        Q: NDArray[np.float64],
        slack_weight: float,
        max_barriers: int,
    ) -> None:
        if max_barriers < 1:
            raise ValueError(f"max_barriers must be >= 1, got {max_barriers}")
        self.layout = QPLayout(int(max_barriers))
        Q = np.asarray(Q, dtype=np.float64)
        Huu = 2.0 * Q if H is None else np.asarray(H, dtype=np.float64) + 2.0 * Q
        self._twoQ = 2.0 * Q
        P = np.zeros((3, 3))
        P[:2, :2] = Huu
        P[2, 2] = 2.0 * float(slack_weight)
        m = self.layout.n_rows
        A = np.zeros((m, 3))
        A[1 + self.layout.max_barriers, 0] = 1.0
        A[2 + self.layout.max_barriers, 1] = 1.0
        self._problem = QPProblem(
            P=P, q=np.zeros(3), A=A, l=np.full(m, -INF), u=np.full(m, INF),
            layout=self.layout, n_barriers=0, barrier_values=np.zeros(0),
        )
        self._prev_n = 0

    def assemble(
        self,
        u_ref: NDArray[np.float64],
        clf: tuple[float, float, NDArray[np.float64]] | None,
        barriers: BarrierTerms,
        alpha: float,
        u_lower: NDArray[np.float64],
        u_upper: NDArray[np.float64],
        gamma: float = 0.0,
    ) -> QPProblem:
        """Write one instance from raw barrier terms (normalised here) into the reused buffers and return them.

        The engine's barriers come normalised from its kernel (:meth:`assemble_rows`); this path is for terms
        computed elsewhere (the HOCBF of Remark 3, a user's barrier).

        Args:
            u_ref: The control the objective tracks (the paper's previous control, or a policy's
                proposal) [m/s, rad/s].
            clf: ``(V, L_fV, L_gV)`` for the CLF row, or ``None`` to disable it.
            barriers: Terms of the barriers in use; at most ``max_barriers``.
            alpha: CBF class-K gain α [1/s].
            u_lower: Lower input bounds (v, ω) [m/s, rad/s].
            u_upper: Upper input bounds (v, ω) [m/s, rad/s].
            gamma: CLF class-K gain γ [1/s] (ignored without ``clf``).

        Returns:
            The assembler's :class:`QPProblem` (overwritten by the next call; ``copy()`` to keep it).
        """
        a = barriers.Lgh
        b = barriers.Lfh + barriers.dhdt
        b += alpha * barriers.h
        scale = np.sqrt(np.einsum("ij,ij->i", a, a))
        np.maximum(scale, TINY_GRADIENT, out=scale)
        np.divide(1.0, scale, out=scale)
        a_hat = a * scale[:, None]
        b *= -scale  # b̂ = −(L_f h + ∂h/∂t + α h)/‖L_g h‖
        # Smallest value â·u takes on the box: a row the whole box satisfies is redundant.
        mid = 0.5 * (u_lower + u_upper)
        half = 0.5 * (u_upper - u_lower)
        used = a_hat @ mid - np.abs(a_hat) @ half < b + REDUNDANT_MARGIN
        return self.assemble_rows(u_ref, clf, a_hat, b, used, barriers.h, u_lower, u_upper, gamma)

    def assemble_rows(
        self,
        u_ref: NDArray[np.float64],
        clf: tuple[float, float, NDArray[np.float64]] | None,
        a_hat: NDArray[np.float64],
        b_hat: NDArray[np.float64],
        used: NDArray[np.bool_],
        h: NDArray[np.float64],
        u_lower: NDArray[np.float64],
        u_upper: NDArray[np.float64],
        gamma: float = 0.0,
    ) -> QPProblem:
        """Write one instance from normalised rows ``â·u ≥ b̂`` (the engine's, :func:`cbf_gym.control.rows.rows_kernel`).

        Args:
            u_ref: The tracked control [m/s, rad/s].
            clf: ``(V, L_fV, L_gV)`` for the CLF row, or ``None`` to disable it.
            a_hat: Normalised rows (B, 2), B at most ``max_barriers``.
            b_hat: Their right-hand sides (B,).
            used: Rows handed to the solver (B,); the others get l = −∞ (no constraint).
            h: The rows' barrier values (B,), kept as ``barrier_values``.
            u_lower: Lower input bounds (v, ω) [m/s, rad/s].
            u_upper: Upper input bounds (v, ω) [m/s, rad/s].
            gamma: CLF class-K gain γ [1/s] (ignored without ``clf``).

        Returns:
            The assembler's :class:`QPProblem` (overwritten by the next call; ``copy()`` to keep it).
        """
        lay = self.layout
        n = b_hat.shape[0]
        if n > lay.max_barriers:
            raise ValueError(f"{n} barriers exceed max_barriers={lay.max_barriers}")
        qp = self._problem
        qp.q[:2] = -(self._twoQ @ u_ref)
        if clf is None:
            qp.A[0, :] = 0.0
            qp.u[0] = INF
        else:
            V, LfV, LgV = clf
            qp.A[0, 0], qp.A[0, 1], qp.A[0, 2] = LgV[0], LgV[1], -1.0
            qp.u[0] = -LfV - gamma * V

        first = lay.barrier_rows.start
        # Clear only the rows the previous call used beyond this one's.
        if self._prev_n > n:
            qp.A[first + n:first + self._prev_n, 0:2] = 0.0
            qp.l[first + n:first + self._prev_n] = -INF
        self._prev_n = n
        if n:
            qp.A[first:first + n, 0:2] = a_hat
            qp.l[first:first + n] = np.where(used, b_hat, -INF)
        box = lay.box_rows
        qp.l[box] = u_lower
        qp.u[box] = u_upper
        qp.n_barriers = n
        qp.barrier_values = h
        return qp
