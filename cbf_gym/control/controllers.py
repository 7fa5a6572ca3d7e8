"""The paper's CLF-CBF-QP handed to a solver back end (daqp, OSQP): :class:`CLFCBFQP`.

Its rows (the CBFs with their sampled-data tightening, and the CLF's terms) come from the engine's compiled
kernel, :func:`cbf_gym.control.rows.rows_kernel` (one implementation, the one the safety filter's exact QP solves);
only the HOCBF of Remark 3, which the engine does not run, is computed here in numpy. No gym import: it reads the
world through plain arrays (the same fields as the environment's ``safety_state()``), inside and outside the env.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cbf_gym.control.kernel_consts import filter_consts
from cbf_gym.control.rows import rows_kernel
from cbf_gym.core.certificates import BarrierTerms, Walls, hocbf_fixed_speed
from cbf_gym.core.qp import QPAssembler, QPProblem
from cbf_gym.params import BARRIER_KINDS, SHORTCUT_MARGIN, Params
from cbf_gym.solvers.backends import QPResult, QPSolver, SolveStatus, make_solver

__all__ = ["CLFCBFQP", "brake_action"]



def brake_action() -> NDArray[np.float64]:
    """The braking fallback: (v, ω) = (0, 0) [m/s, rad/s]."""
    return np.zeros(2)


class CLFCBFQP:
    """The paper's CLF-CBF-QP (eq. optimal_problem), or its pure CBF filter form.

    Args:
        params: All parameters (robot geometry and bounds, weights, gains, solver).
        barrier: ``"rear_axle"`` (the paper's CBF), ``"traditional"`` (Remark 2, no ω in L_g h) or
            ``"hocbf"`` (Remark 3, linear speed fixed at ``params.controller.hocbf_speed``).
        clf: Include the relaxed CLF row and the ½uᵀHu term (the paper's controller). Without it
            the QP is the minimally invasive filter ``min (u − u_ref)ᵀQ(u − u_ref)``.
        margin: Extra clearance added to every safe radius and to the robot radius for walls [m].
        max_barriers: Barrier rows reserved (default ``params.solver.max_barriers``).
        solver: A back end; default built from ``params.solver``.
        sampled_data: Tighten every CBF row for the held control (zero-order hold over Δt): the
            condition becomes L_f h + L_g h·u + ∂h/∂t + αh ≥ ε_i with ε_i bounding the second-order
            drift of h within a step (see :meth:`tightening`), so that h ≥ 0 at the start of a step
            implies h ≥ 0 throughout it. The safety filter turns this on.
        shortcut: Without the CLF row, return ``u_ref`` itself, without a solver call, when it already
            satisfies every CBF row and the box: it is then the exact minimiser of
            (u − u_ref)ᵀQ(u − u_ref). The safety filter turns this on; ``last_problem`` is then ``None``.

    Example:
        >>> import numpy as np
        >>> ctrl = CLFCBFQP()
        >>> res = ctrl.solve(np.zeros(3), np.array([5.0, 4.0, 0.0]), np.array([[2.0, 2.0]]),
        ...                  np.zeros((1, 2)), np.array([0.4]), u_ref=np.zeros(2))
        >>> res.ok
        True
    """

    def __init__(
        self,
        params: Params | None = None,
        barrier: str = "rear_axle",
        clf: bool = True,
        margin: float = 0.0,
        max_barriers: int | None = None,
        solver: QPSolver | None = None,
        shortcut: bool = False,
        sampled_data: bool = False,
    ) -> None:
        self.params = params if params is not None else Params()
        if barrier not in BARRIER_KINDS:
            raise ValueError(f"barrier must be one of {BARRIER_KINDS}, got {barrier!r}")
        if not np.isfinite(margin) or margin < 0:
            raise ValueError(f"margin must be finite and >= 0, got {margin!r}")
        self.barrier = barrier
        self.use_clf = bool(clf)
        self.margin = float(margin)
        c = self.params.controller
        self.assembler = QPAssembler(
            c.H if self.use_clf else None, c.Q, c.slack_weight,
            max_barriers or self.params.solver.max_barriers,
        )
        self.solver: QPSolver = solver if solver is not None else make_solver(self.params.solver)
        r = self.params.robot
        self._u_hi = np.array([r.v_max, r.omega_max])
        self._u_lo = -self._u_hi
        if barrier == "hocbf":
            self._u_lo = np.array([c.hocbf_speed, -r.omega_max])
            self._u_hi = np.array([c.hocbf_speed, r.omega_max])
        self.last_problem: QPProblem | None = None
        self.shortcut = bool(shortcut) and not self.use_clf
        if sampled_data and barrier == "hocbf":
            raise ValueError("sampled_data tightening is defined for the rear_axle and traditional barriers")
        self.sampled_data = bool(sampled_data)
        # the kernel's constants: the rows' point, margin and tightening (the HOCBF takes only its walls there)
        point = r.lookahead if barrier == "rear_axle" else 0.0
        self._consts = filter_consts(self.params, point, self.margin, self.sampled_data and barrier != "hocbf",
                                     self.use_clf)
        self._buf: dict[tuple[int, int], tuple[NDArray[np.float64] | NDArray[np.bool_], ...]] = {}

    @property
    def max_barriers(self) -> int:
        """Barrier rows available (obstacles plus walls)."""
        return self.assembler.layout.max_barriers

    def reset(self) -> None:
        """Forget solver warm starts."""
        self.solver.reset()

    def _rows(self, state: NDArray[np.float64], goal: NDArray[np.float64] | None, positions: NDArray[np.float64],
              velocities: NDArray[np.float64], radii: NDArray[np.float64],
              walls: Walls | None) -> tuple[NDArray[np.float64], ...]:
        """The kernel's rows of one world: ``(terms (R, 5), a_hat (R, 2), b_hat (R,), used (R,), clf (3,))``.

        The inputs are copied into reused buffers of one dtype and layout (one compiled signature); with the HOCBF
        only the walls go through the kernel. ``clf`` holds (V, L_gV) when ``goal`` is given.
        """
        m = 0 if self.barrier == "hocbf" else positions.shape[0]
        w = 0 if walls is None else len(walls)
        buf = self._buf.get((m, w))
        if buf is None:
            buf = self._buf[(m, w)] = (
                np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, m, 2)), np.zeros((1, m, 2)), np.zeros((1, m)),
                np.ones((1, m), dtype=np.bool_), np.zeros((1, w, 2)), np.zeros((1, w)), np.ones((1, w), dtype=np.bool_),
                np.empty((1, m + w, 5)), np.empty((1, m + w, 2)), np.empty((1, m + w)),
                np.empty((1, m + w), dtype=np.bool_), np.empty(1), np.zeros((1, 3)))
        robot, g, pos, vel, rad, omask, normals, offsets, wmask, terms, a_hat, b_hat, used, min_h, clf = buf
        robot[0] = state
        if goal is not None:
            g[0] = goal
        if m:
            pos[0], vel[0], rad[0] = positions, velocities, radii
        if w:
            assert walls is not None
            normals[0], offsets[0] = walls.normals, walls.offsets
        rows_kernel(robot, g, pos, vel, rad, omask, normals, offsets, wmask, self._consts, goal is not None, terms,
                    a_hat, b_hat, used, min_h, clf)
        return terms[0], a_hat[0], b_hat[0], used[0], clf[0]

    def barriers(
        self,
        state: ArrayLike,
        positions: ArrayLike,
        velocities: ArrayLike,
        radii: ArrayLike,
        walls: Walls | None = None,
    ) -> BarrierTerms:
        """Barrier terms of every obstacle (then every wall) for this controller's CBF kind.

        With ``sampled_data`` the tightening is inside ``Lfh`` (L_f h − ε). New arrays, the kernel's values.
        """
        state, positions, velocities, radii = _world(state, positions, velocities, radii)
        return self._terms(state, positions, velocities, radii, self._rows(state, None, positions, velocities, radii,
                                                                            walls)[0])

    def _terms(self, state: NDArray[np.float64], positions: NDArray[np.float64], velocities: NDArray[np.float64],
               radii: NDArray[np.float64], terms: NDArray[np.float64]) -> BarrierTerms:
        """The kernel's raw ``terms`` as :class:`BarrierTerms` (new arrays), the HOCBF's obstacles first for it."""
        out = BarrierTerms(h=terms[:, 0].copy(), Lfh=terms[:, 1].copy(), Lgh=terms[:, 2:4].copy(),
                           dhdt=terms[:, 4].copy())
        if self.barrier != "hocbf":
            return out
        c = self.params.controller
        return BarrierTerms.concatenate(
            hocbf_fixed_speed(state, c.hocbf_speed, c.alpha, positions, velocities,
                              radii + (self.params.robot.radius + self.margin)), out)

    def clf_terms(self, state: ArrayLike, goal: ArrayLike) -> tuple[float, float, NDArray[np.float64]]:
        """The CLF's ``(V, L_fV, L_gV)`` at ``state`` for ``goal`` (L_fV = 0: no drift), the kernel's values."""
        state = np.asarray(state, dtype=np.float64).reshape(3)
        clf = self._rows(state, np.asarray(goal, dtype=np.float64).reshape(3), np.zeros((0, 2)), np.zeros((0, 2)),
                         np.zeros(0), None)[4]
        return float(clf[0]), 0.0, clf[1:3].copy()

    def solve(
        self,
        state: ArrayLike,
        goal: ArrayLike,
        positions: ArrayLike,
        velocities: ArrayLike,
        radii: ArrayLike,
        u_ref: ArrayLike,
        walls: Walls | None = None,
    ) -> QPResult:
        """Solve one QP.

        Args:
            state: Rear-axle pose (x [m], y [m], θ [rad]).
            goal: Goal pose (x [m], y [m], θ [rad]) (unused without the CLF row).
            positions: Obstacle centres (N, 2) [m].
            velocities: Obstacle velocities (N, 2) [m/s].
            radii: Obstacle radii (N,) [m].
            u_ref: The tracked control: the previous control (paper) or a proposal (filter).
            walls: Optional arena walls, added as barriers after the obstacles.

        Returns:
            The solver's :class:`QPResult`; ``u`` is NaN unless ``ok``.
        """
        state, positions, velocities, radii = _world(state, positions, velocities, radii)
        n_total = positions.shape[0] + (len(walls) if walls is not None else 0)
        if n_total > self.max_barriers:
            raise ValueError(
                f"{n_total} obstacles and walls exceed max_barriers={self.max_barriers}; "
                "raise SolverParams.max_barriers"
            )
        goal = np.asarray(goal, dtype=np.float64).reshape(3) if self.use_clf else None
        terms, a_hat, b_hat, used, clf_row = self._rows(state, goal, positions, velocities, radii, walls)
        u_ref = np.asarray(u_ref, dtype=np.float64)
        clf = (float(clf_row[0]), 0.0, clf_row[1:3]) if self.use_clf else None
        c = self.params.controller
        if self.barrier == "hocbf":
            problem = self.assembler.assemble(u_ref, clf, self._terms(state, positions, velocities, radii, terms),
                                              c.alpha, self._u_lo, self._u_hi, gamma=c.gamma)
        else:
            if self.shortcut:
                result = self._already_safe(a_hat, b_hat, terms[:, 0], u_ref)
                if result is not None:
                    self.last_problem = None
                    return result
            problem = self.assembler.assemble_rows(u_ref, clf, a_hat, b_hat, used, terms[:, 0].copy(), self._u_lo,
                                                   self._u_hi, gamma=c.gamma)
        self.last_problem = problem
        return self.solver.solve(problem)

    def _already_safe(self, a_hat: NDArray[np.float64], b_hat: NDArray[np.float64], h: NDArray[np.float64],
                      u_ref: NDArray[np.float64]) -> QPResult | None:
        """``u_ref`` as the exact answer if it satisfies every barrier row and the box, else ``None``."""
        t0 = time.perf_counter()
        if not (np.all(u_ref >= self._u_lo) and np.all(u_ref <= self._u_hi)):
            return None
        if b_hat.size and (a_hat @ u_ref - b_hat).min() < SHORTCUT_MARGIN:  # in the units of the normalised rows
            return None
        return QPResult(u=u_ref.copy(), delta=0.0, status=SolveStatus.SOLVED, active=(), h=h.copy(), iterations=0,
                        solve_time=time.perf_counter() - t0, objective=0.0, violation=0.0)


def _world(state: ArrayLike, positions: ArrayLike, velocities: ArrayLike,
           radii: ArrayLike) -> tuple[NDArray[np.float64], ...]:
    """One world's arrays as float64: pose (3,), centres and velocities (M, 2), radii (M,).

    Raises:
        ValueError: A pose that is not 3 numbers, or arrays of different obstacle counts (naming the field).
    """
    out = (np.asarray(state, dtype=np.float64).reshape(-1), np.asarray(positions, dtype=np.float64).reshape(-1, 2),
           np.asarray(velocities, dtype=np.float64).reshape(-1, 2), np.asarray(radii, dtype=np.float64).reshape(-1))
    if out[0].shape != (3,):
        raise ValueError(f"state must be a pose (x, y, θ), got {out[0].shape[0]} numbers")
    m = out[1].shape[0]
    for name, arr in (("velocities", out[2]), ("radii", out[3])):
        if arr.shape[0] != m:
            raise ValueError(f"{name} must describe the {m} obstacles of positions, got {arr.shape[0]}")
    return out
