"""Controllers built on the CLF-CBF-QP: the paper's controller and the CLF-only nominal controller.

Pure numpy plus a solver back end; no gym import. Both read the world through plain arrays (the
same fields as the environment's ``safety_state()``), so they work inside and outside the env.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cbf_gym.control.kernel_consts import point_bounds
from cbf_gym.core.certificates import (
    BarrierTerms,
    QuadraticCLF,
    Walls,
    hocbf_fixed_speed,
    point_barriers,
    wall_cbf,
)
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
        self.clf = QuadraticCLF(c.P)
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
        point = r.lookahead if barrier == "rear_axle" else 0.0
        # bounds on the controlled point's speed [m/s] and acceleration [m/s²] under a held (v, ω)
        self._point_speed, self._point_accel = point_bounds(point, r.v_max, r.omega_max)

    @property
    def max_barriers(self) -> int:
        """Barrier rows available (obstacles plus walls)."""
        return self.assembler.layout.max_barriers

    def reset(self) -> None:
        """Forget solver warm starts."""
        self.solver.reset()

    def barriers(
        self,
        state: NDArray[np.float64],
        positions: NDArray[np.float64],
        velocities: NDArray[np.float64],
        radii: NDArray[np.float64],
        walls: Walls | None = None,
    ) -> BarrierTerms:
        """Barrier terms of every obstacle (then every wall) for this controller's CBF kind."""
        r = self.params.robot
        safe = radii + (r.radius + self.margin)
        if self.barrier == "hocbf":
            terms = hocbf_fixed_speed(state, self.params.controller.hocbf_speed,
                                      self.params.controller.alpha, positions, velocities, safe)
            if walls is not None and len(walls):
                terms = BarrierTerms.concatenate(
                    terms, wall_cbf(state, 0.0, walls.normals, walls.offsets, r.radius + self.margin))
            return terms
        lookahead = r.lookahead if self.barrier == "rear_axle" else 0.0
        if walls is None:
            terms = point_barriers(state, lookahead, positions, velocities, safe)
        else:
            terms = point_barriers(state, lookahead, positions, velocities, safe, walls.normals, walls.offsets,
                                   r.radius + self.margin)
        if not self.sampled_data:
            return terms
        eps = self.tightening(terms.h, velocities, safe)
        return BarrierTerms(h=terms.h, Lfh=terms.Lfh - eps, Lgh=terms.Lgh, dhdt=terms.dhdt)

    def tightening(
        self, h: NDArray[np.float64], velocities: NDArray[np.float64], safe_radii: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Per-row tightening ε_i of the sampled-data CBF condition.

        With u held over Δt and obstacles at constant velocity, h(t₀ + τ) ≥ h₀ + ḣ₀τ − kτ², where
        k = ‖Δ‖_max·a for a circle (h = ‖Δ‖² − r², ‖Δ‖_max = ‖Δ(t₀)‖ + (point speed + obstacle speed)·Δt)
        and k = ½a for a wall (h linear in the point), a = ω_max·√(v_max² + l²ω_max²) bounding the
        controlled point's acceleration. That lower bound is concave in τ, so it stays ≥ 0 on [0, Δt]
        if it is at τ = Δt; with ḣ₀ ≥ −αh₀ + ε this holds for ε = max(0, k·Δt − h₀·(1/Δt − α)). Far from
        the boundary ε is 0; at the boundary it asks the robot to move away just fast enough, and a
        policy that keeps pushing settles about k·Δt² inside its barrier, never through it.

        Args:
            h: Barrier values h₀, obstacles first then walls.
            velocities: Obstacle velocities (N, 2) [m/s].
            safe_radii: Obstacle safe radii (N,) [m].

        Returns:
            ε per row [m²/s for circles, m/s for walls].
        """
        dt = self.params.sim.dt
        alpha = self.params.controller.alpha
        n = safe_radii.shape[0]
        k = np.full(h.shape[0], 0.5 * self._point_accel)
        if n:
            dist = np.sqrt(np.maximum(h[:n] + safe_radii * safe_radii, 0.0))
            reach = dist + (self._point_speed + np.hypot(velocities[:, 0], velocities[:, 1])) * dt
            k[:n] = reach * self._point_accel
        eps = k * dt - h * (1.0 / dt - alpha)
        np.maximum(eps, 0.0, out=eps)
        return eps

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
        state = np.asarray(state, dtype=np.float64)
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        velocities = np.asarray(velocities, dtype=np.float64).reshape(-1, 2)
        radii = np.asarray(radii, dtype=np.float64).reshape(-1)
        n_total = positions.shape[0] + (len(walls) if walls is not None else 0)
        if n_total > self.max_barriers:
            raise ValueError(
                f"{n_total} obstacles and walls exceed max_barriers={self.max_barriers}; "
                "raise SolverParams.max_barriers"
            )
        terms = self.barriers(state, positions, velocities, radii, walls)
        u_ref = np.asarray(u_ref, dtype=np.float64)
        if self.shortcut:
            result = self._already_safe(terms, u_ref)
            if result is not None:
                self.last_problem = None
                return result
        clf = None
        if self.use_clf:
            clf = self.clf.evaluate(state, np.asarray(goal, dtype=np.float64))
        problem = self.assembler.assemble(
            u_ref, clf, terms, self.params.controller.alpha, self._u_lo, self._u_hi,
            gamma=self.params.controller.gamma,
        )
        self.last_problem = problem
        return self.solver.solve(problem)

    def _already_safe(self, terms: BarrierTerms, u_ref: NDArray[np.float64]) -> QPResult | None:
        """``u_ref`` as the exact answer if it satisfies every barrier row and the box, else ``None``."""
        t0 = time.perf_counter()
        if not (np.all(u_ref >= self._u_lo) and np.all(u_ref <= self._u_hi)):
            return None
        a, b = terms.constraint(self.params.controller.alpha)
        slack = a @ u_ref - b
        norm = np.sqrt(np.einsum("ij,ij->i", a, a))
        np.maximum(norm, 1e-12, out=norm)
        slack /= norm  # in the units of the normalised QP rows
        if slack.size and slack.min() < SHORTCUT_MARGIN:
            return None
        return QPResult(u=u_ref.copy(), delta=0.0, status=SolveStatus.SOLVED, active=(), h=terms.h, iterations=0,
                        solve_time=time.perf_counter() - t0, objective=0.0, violation=0.0)

