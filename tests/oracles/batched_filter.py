"""The safety filter's one-step CLF-CBF-QP for N worlds at once: rows, shortcut, exact solve, fallback.

:class:`BatchedCBFQP` is :class:`cbf_gym.CLFCBFQP` as the safety filter builds it (``shortcut=True``,
the rear-axle or traditional barrier, optional CLF row and sampled-data tightening) plus the filter's
maximin fallback, over a :class:`cbf_gym.SafetyBatch`: barrier terms and tightening for all
N × (M + W) rows in one pass (:mod:`cbf_gym.core.batched`), the already-safe shortcut as a mask, and
the batched exact solver (:mod:`cbf_gym.solvers.batched`) on the rest. Each world's answer equals the
single filter's (daqp) to round-off; no gym.

The pure filter (no CLF row) runs by default on the compiled form of the same computation,
:mod:`cbf_gym.control.compiled_filter` (numba; ``backend="compiled"``), whose answers equal this numpy
kernel's (``backend="numpy"``, the reference) to round-off; infeasible worlds take the numpy fallback
in both. The CLF variant stays on numpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.params import Params
from cbf_gym.solvers.base import ACTIVE_TOL
from oracles.batched_fallback import BRAKE, MAXIMIN, NONE, batched_maximin
from oracles.batched_qp import solve_filter_qp
from oracles.batched_rows import (
    batched_clf,
    batched_point_barriers,
    batched_rows,
    batched_tightening,
    point_bounds,
)

__all__ = ["BRAKE", "MAXIMIN", "NONE", "BatchedCBFQP", "BatchedFilterResult"]

_ALL = np.logical_and.reduce
SHORTCUT_MARGIN = 1e-6  # [row units] as cbf_gym.control.controllers: closer proposals go through the solver
FALLBACKS = ("fallback", "brake", "none")
BACKENDS = ("auto", "compiled", "numpy")


@dataclass(frozen=True)
class BatchedFilterResult:
    """One filter step of N worlds.

    Attributes:
        u: Executed physical inputs (v [m/s], ω [rad/s]), shape (N, 2); finite everywhere.
        ok: The QP was solved (its answer executed), shape (N,).
        delta: CLF slack δ (0 without the CLF row; NaN where not ``ok``), shape (N,).
        shortcut: The proposal satisfied every row and was executed without a solve, shape (N,).
        active: Active barrier rows (obstacle columns, then wall columns), shape (N, M + W).
        min_h: Smallest real barrier value [m² obstacles, m walls] (+inf without rows), shape (N,).
        fallback: :data:`NONE`, :data:`MAXIMIN` or :data:`BRAKE` per env, shape (N,).
        a_hat: The normalised barrier rows ``â·u ≥ b̂`` the QP was solved with (obstacles, then walls), (N, M + W, 2).
        b_hat: Their right-hand sides, (N, M + W).
    """

    u: NDArray[np.float64]
    ok: NDArray[np.bool_]
    delta: NDArray[np.float64]
    shortcut: NDArray[np.bool_]
    active: NDArray[np.bool_]
    min_h: NDArray[np.float64]
    fallback: NDArray[np.intp]
    a_hat: NDArray[np.float64]
    b_hat: NDArray[np.float64]


class BatchedCBFQP:
    """The filter's QP and fallback over a :class:`cbf_gym.SafetyBatch` (see the module docstring).

    Args:
        params: Robot bounds, controller weights and gains, dt.
        barrier: ``"rear_axle"`` or ``"traditional"``.
        clf: Add the relaxed CLF row and ½uᵀHu (then no shortcut, as the single controller).
        margin: Extra clearance on every safe radius and on the robot radius for walls [m].
        sampled_data: Tighten every row for the held control (``oracles.certificates.tightening``).
        on_infeasible: ``"fallback"`` (maximin, walls hard), ``"brake"`` ((0, 0)) or ``"none"`` (NaN
            inputs left for the caller, e.g. to raise).
        backend: ``"auto"`` (compiled for the pure filter, numpy with the CLF row), ``"compiled"`` (numba;
            the pure filter only) or ``"numpy"`` (the reference kernel).
        compiled_fallback: With the compiled kernel, run the maximin fallback of infeasible worlds compiled too
            (:func:`cbf_gym.control.compiled_fallback.compiled_maximin`, same answers to ~1e-14; default). ``False``
            runs the numpy :func:`~cbf_gym.control.batched_fallback.batched_maximin` (the reference), whose fixed
            cost per call dominated the compiled kernel's time at N = 256.

    Example:
        >>> import numpy as np
        >>> from cbf_gym.safety_state import SafetyState, SafetyBatch
        >>> s = SafetyState(time=0.0, robot=np.zeros(3), goal=np.array([5.0, 4.0, 0.0]), robot_radius=0.25,
        ...                 lookahead=0.15, obstacle_positions=np.array([[1.0, 0.0]]),
        ...                 obstacle_velocities=np.zeros((1, 2)), obstacle_radii=np.array([0.4]),
        ...                 previous_action=np.zeros(2), walls=None, v_max=2.0, omega_max=1.5, dt=0.1)
        >>> res = BatchedCBFQP().solve(SafetyBatch.stack([s, s]), np.array([[2.0, 0.0], [0.0, 0.0]]))
        >>> res.ok.tolist(), res.shortcut.tolist(), bool(res.u[0, 0] < 2.0)
        ([True, True], [False, True], True)
    """

    def __init__(self, params: Params | None = None, *, barrier: str = "rear_axle", clf: bool = False,
                 margin: float = 0.0, sampled_data: bool = True, on_infeasible: str = "fallback",
                 backend: str = "auto", compiled_fallback: bool = True) -> None:
        self.params = params if params is not None else Params()
        if not isinstance(self.params, Params):
            raise TypeError(f"params must be a cbf_gym.Params, got {type(self.params).__name__}")
        if barrier not in ("rear_axle", "traditional"):
            raise ValueError(f"barrier must be 'rear_axle' or 'traditional', got {barrier!r}")
        if not np.isfinite(margin) or margin < 0:
            raise ValueError(f"margin must be finite and >= 0, got {margin!r}")
        if on_infeasible not in FALLBACKS:
            raise ValueError(f"on_infeasible must be one of {FALLBACKS}, got {on_infeasible!r}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if backend == "compiled" and clf:
            raise ValueError("backend='compiled' serves the pure filter only (clf=False); use 'auto' or 'numpy'")
        self.barrier = barrier
        self.use_clf = bool(clf)
        self.margin = float(margin)
        self.sampled_data = bool(sampled_data)
        self.on_infeasible = on_infeasible
        r = self.params.robot
        self.u_max = np.array([r.v_max, r.omega_max])
        self.lookahead = r.lookahead if barrier == "rear_axle" else 0.0
        self._point_speed, self._point_accel = point_bounds(self.lookahead, r.v_max, r.omega_max)
        self.backend = "numpy" if backend == "numpy" or self.use_clf else "compiled"
        if self.backend == "compiled":  # numba is imported (and the kernel loaded from its cache) only here
            from cbf_gym.control.compiled_fallback import compiled_maximin
            from cbf_gym.control.compiled_filter import filter_kernel
            from cbf_gym.control.kernel_consts import filter_consts

            self._compiled = filter_kernel
            self._compiled_maximin = compiled_maximin if compiled_fallback else None
            self._constants = filter_consts(self.params, self.lookahead, self.margin, self.sampled_data)

    def solve(self, batch: Any, u_ref: NDArray[np.float64]) -> BatchedFilterResult:
        """Filter N proposals against N worlds.

        Args:
            batch: A :class:`cbf_gym.SafetyBatch` (or anything with its fields).
            u_ref: Physical proposals (N, 2) [m/s, rad/s], inside the input box.

        Returns:
            The :class:`BatchedFilterResult`.
        """
        if self.backend == "compiled":
            return self._solve_compiled(batch, u_ref)
        c, r = self.params.controller, self.params.robot
        alpha = c.alpha
        lo, hi = -self.u_max, self.u_max
        u_ref = np.asarray(u_ref, dtype=np.float64)
        n = u_ref.shape[0]
        m = batch.obstacle_radii.shape[1]
        safe = batch.obstacle_radii + (r.radius + self.margin)
        terms = batched_point_barriers(batch.robot, self.lookahead, batch.obstacle_positions,
                                       batch.obstacle_velocities, safe, batch.obstacle_mask, batch.wall_normals,
                                       batch.wall_offsets, batch.wall_mask, r.radius + self.margin)
        if self.sampled_data:
            eps = batched_tightening(terms.h, batch.obstacle_velocities, safe, self._point_speed,
                                     self._point_accel, self.params.sim.dt, alpha)
            terms = terms.tightened(eps)
        a_hat, b_hat, used = batched_rows(terms, alpha, lo, hi)
        mask = terms.mask
        min_h = np.minimum.reduce(np.where(mask, terms.h, np.inf), axis=1, initial=np.inf)
        u = u_ref.copy()
        ok = np.ones(n, dtype=bool)
        delta = np.zeros(n)
        active = np.zeros(mask.shape, dtype=bool)
        fallback = np.zeros(n, dtype=np.intp)
        if self.use_clf:
            shortcut = np.zeros(n, dtype=bool)
        else:
            slack = a_hat[:, :, 0] * u_ref[:, 0:1] + a_hat[:, :, 1] * u_ref[:, 1:2] - b_hat
            in_box = np.logical_and.reduce((u_ref >= lo) & (u_ref <= hi), axis=1)
            shortcut = in_box & np.logical_and.reduce((slack >= SHORTCUT_MARGIN) | ~mask, axis=1)
        todo = np.nonzero(~shortcut)[0]
        if todo.size:
            clf = None
            if self.use_clf:
                V, LfV, LgV = batched_clf(c.P, batch.robot[todo], batch.goal[todo])
                clf = (LgV, -LfV - c.gamma * V)
            res = solve_filter_qp(u_ref[todo], a_hat[todo], b_hat[todo], used[todo], c.Q, lo, hi,
                                  H=c.H if self.use_clf else None, clf=clf, slack_weight=c.slack_weight)
            u[todo] = res.u
            ok[todo] = res.ok
            delta[todo] = res.delta
            solved = todo[res.ok]
            us = u[solved]
            row_slack = a_hat[solved, :, 0] * us[:, 0:1] + a_hat[solved, :, 1] * us[:, 1:2] - b_hat[solved]
            active[solved] = used[solved] & (row_slack <= ACTIVE_TOL)
            bad = todo[~res.ok]
            if bad.size and self.on_infeasible == "fallback":
                obstacle_rows = mask[bad].copy()
                obstacle_rows[:, m:] = False
                wall_rows = mask[bad] & ~obstacle_rows
                u[bad], fallback[bad] = batched_maximin(a_hat[bad], b_hat[bad], obstacle_rows, wall_rows, lo, hi)
            elif bad.size and self.on_infeasible == "brake":
                u[bad] = 0.0
                fallback[bad] = BRAKE
        return BatchedFilterResult(u=u, ok=ok, delta=delta, shortcut=shortcut, active=active, min_h=min_h,
                                   fallback=fallback, a_hat=a_hat, b_hat=b_hat)

    def _solve_compiled(self, batch: Any, u_ref: NDArray[np.float64]) -> BatchedFilterResult:
        """:meth:`solve` of the pure filter on the compiled kernel; infeasible worlds take the numpy fallback."""
        u, ok, shortcut, active, min_h, a_hat, b_hat, _used = self._compiled(batch, u_ref, self._constants)
        n = u.shape[0]
        fallback = np.zeros(n, dtype=np.intp)
        delta = np.zeros(n)
        if not _ALL(ok):
            bad = np.flatnonzero(~ok)
            delta[bad] = np.nan
            if self.on_infeasible == "fallback" and self._compiled_maximin is not None:
                self._compiled_maximin(bad, a_hat, b_hat, batch.obstacle_mask, batch.wall_mask, self._constants, u,
                                       fallback)
            elif self.on_infeasible == "fallback":
                m = batch.obstacle_radii.shape[1]
                mask = np.concatenate((batch.obstacle_mask[bad], batch.wall_mask[bad]), axis=1)
                obstacle_rows = mask.copy()
                obstacle_rows[:, m:] = False
                u[bad], fallback[bad] = batched_maximin(a_hat[bad], b_hat[bad], obstacle_rows, mask & ~obstacle_rows,
                                                        -self.u_max, self.u_max)
            elif self.on_infeasible == "brake":
                u[bad] = 0.0
                fallback[bad] = BRAKE
        return BatchedFilterResult(u=u, ok=ok, delta=delta, shortcut=shortcut, active=active, min_h=min_h,
                                   fallback=fallback, a_hat=a_hat, b_hat=b_hat)
