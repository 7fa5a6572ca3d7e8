"""The compiled kernels' scalar parameters: typed records built once from :class:`~cbf_gym.params.Params`.

Each kernel takes its constants as one read-only numpy record (a structured array of length 1) and reads named
fields (``k = consts[0]; k.lookahead``): typed, no positional float arrays, and one argument that numba's
dispatcher types in ~0.1 µs (a ``NamedTuple`` of the same fields costs ~1.5 µs per call, which the N = 1 faces pay
every step). The tolerances come from :mod:`cbf_gym.params`, their one place.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.compiled_filter import inverse_cholesky
from cbf_gym.params import (
    ACTIVE_TOL,
    FALLBACK_REG,
    FEAS_TOL,
    REDUNDANT_MARGIN,
    SHORTCUT_MARGIN,
    TINY_GRADIENT,
    TINY_PIVOT,
    Params,
)

__all__ = ["FILTER_CONSTS", "LAYER_CONSTS", "filter_consts", "layer_consts", "point_bounds"]

_F, _I = np.float64, np.int64

FILTER_CONSTS = np.dtype([
    ("lookahead", _F),  # l of the barrier's point [m] (0 for the centre-point barrier)
    ("radius", _F),  # robot radius plus margin [m]
    ("point_speed", _F),  # bound on the point's speed under a held (v, ω) [m/s]
    ("point_accel", _F),  # bound on its acceleration [m/s²]
    ("dt", _F),  # control period [s]
    ("alpha", _F),  # CBF gain α [1/s]
    ("sampled", np.bool_),  # tighten every row for the held control
    ("v_max", _F), ("omega_max", _F),  # input box [m/s], [rad/s]
    ("feas_tol", _F), ("tiny", _F), ("redundant", _F), ("tiny_gradient", _F), ("shortcut_margin", _F),
    ("active_tol", _F), ("fallback_reg", _F),  # the tolerances of cbf_gym.params
    ("li00", _F), ("li10", _F), ("li11", _F),  # L⁻¹ = [[li00, 0], [li10, li11]] of P = 2Q = LLᵀ
    ("q00", _F), ("q01", _F), ("q10", _F), ("q11", _F),  # Q row-major
    ("clf", np.bool_),  # the paper's relaxed CLF row and ½uᵀHu in the objective
    ("gamma", _F), ("slack_weight", _F),  # γ [1/s] and p of the CLF row
    ("h00", _F), ("h01", _F), ("h11", _F),  # H (symmetric)
    ("p00", _F), ("p01", _F), ("p02", _F), ("p11", _F), ("p12", _F), ("p22", _F),  # the CLF's P (symmetric)
])
"""The one-step filter's record (:func:`cbf_gym.control.compiled_filter.onestep_kernel`, the maximin fallback)."""

LAYER_CONSTS = np.dtype([
    ("dt", _F),  # control period [s]
    ("lookahead", _F),  # l, rear axle to robot centre [m]
    ("radius", _F),  # robot radius [m]
    ("margin", _F),  # smallest predicted clearance of a verified plan [m]
    ("steps", _I),  # horizon S [steps]
    ("chunk", _I),  # candidates of the search's first pass
    ("search_backups", _I),  # backups tried after each candidate of the first two passes
    ("tolerance", _F),  # prediction cache: largest mismatch that shifts rather than recomputes [m], [m/s]
    ("refresh", _I),  # remaining steps of the last verified plan below which the held search runs [steps]
])
"""The horizon layer's record (:func:`cbf_gym.control.horizon_kernels.decide_kernel`)."""


def _record(dtype: np.dtype, **fields: Any) -> NDArray[np.void]:
    missing = set(dtype.names or ()) - set(fields)
    if missing or set(fields) - set(dtype.names or ()):
        raise ValueError(f"record fields must be exactly {dtype.names}, missing {sorted(missing)}")
    rec = np.zeros(1, dtype=dtype)
    for name, value in fields.items():
        rec[name] = value
    rec.setflags(write=False)
    return rec


def point_bounds(lookahead: float, v_max: float, omega_max: float) -> tuple[float, float]:
    """Speed [m/s] and acceleration [m/s²] bounds of the point l ahead of the axle under a held (v, ω).

    ċ = v·e_θ + lω·e_θ⊥ and c̈ = vω·e_θ⊥ − lω²·e_θ, so ‖ċ‖ ≤ √(v_max² + l²ω_max²) and ‖c̈‖ ≤ ω_max·‖ċ‖_max.
    """
    speed = math.hypot(v_max, lookahead * omega_max)
    return speed, omega_max * speed


def filter_consts(params: Params, lookahead: float, margin: float = 0.0, sampled_data: bool = True,
                  clf: bool = False) -> NDArray[np.void]:
    """The one-step filter's constants (a :data:`FILTER_CONSTS` record).

    Args:
        params: Robot, controller (α, Q) and control period.
        lookahead: l of the barrier's point [m] (``params.robot.lookahead``, or 0 for the centre-point barrier).
        margin: Extra clearance on every safe radius [m].
        sampled_data: Tighten the rows for the held control.
        clf: Add the paper's relaxed CLF row (weights P, H, p, γ of ``params.controller``).

    Returns:
        The record, read-only, shape (1,).
    """
    r, c = params.robot, params.controller
    Q = c.Q  # validated by ControllerParams: finite, symmetric, positive definite
    li00, li10, li11 = inverse_cholesky(2.0 * float(Q[0, 0]), 2.0 * float(Q[1, 0]), 2.0 * float(Q[1, 1]))  # P = 2Q
    speed, accel = point_bounds(lookahead, r.v_max, r.omega_max)
    return _record(FILTER_CONSTS, lookahead=lookahead, radius=r.radius + margin, point_speed=speed,
                   point_accel=accel, dt=params.sim.dt, alpha=c.alpha, sampled=bool(sampled_data), v_max=r.v_max,
                   omega_max=r.omega_max, feas_tol=FEAS_TOL, tiny=TINY_PIVOT, redundant=REDUNDANT_MARGIN,
                   tiny_gradient=TINY_GRADIENT, shortcut_margin=SHORTCUT_MARGIN, active_tol=ACTIVE_TOL,
                   fallback_reg=FALLBACK_REG, li00=li00, li10=li10, li11=li11,
                   q00=Q[0, 0], q01=Q[0, 1], q10=Q[1, 0], q11=Q[1, 1], clf=bool(clf), gamma=c.gamma,
                   slack_weight=c.slack_weight, h00=c.H[0, 0], h01=c.H[0, 1], h11=c.H[1, 1], p00=c.P[0, 0],
                   p01=c.P[0, 1], p02=c.P[0, 2], p11=c.P[1, 1], p12=c.P[1, 2], p22=c.P[2, 2])


def layer_consts(params: Params, steps: int) -> NDArray[np.void]:
    """The horizon layer's constants (a :data:`LAYER_CONSTS` record) for a horizon of ``steps`` control steps."""
    hp, r, dt = params.horizon, params.robot, params.sim.dt
    return _record(LAYER_CONSTS, dt=dt, lookahead=r.lookahead, radius=r.radius, margin=hp.clearance_margin,
                   steps=steps, chunk=hp.search_chunk, search_backups=hp.search_backups,
                   tolerance=hp.match_tolerance, refresh=round(hp.hold_refresh / dt))
