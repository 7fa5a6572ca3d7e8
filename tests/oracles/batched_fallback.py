"""The maximin fallback of :mod:`cbf_gym.control.fallback`, batched over environments. Pure numpy.

The same problem as :func:`cbf_gym.control.fallback.maximin_action`, for N worlds at once:

    min ½ε(‖u‖² + t²) − t   s.t.   â_i·u − b̂_i ≥ t (obstacles), â_j·u ≥ b̂_j (walls, hard), u in the box,

with the same ε, the same "t ≤ 0 when there is no obstacle" row, the same clip to the box and the same
guard "never worse than braking on the worst obstacle condition, else brake". Up to the constant
½ε‖c‖², the objective is ½ε‖z − c‖² with c = (0, 0, 1/ε), so the problem is the Euclidean projection
of c onto a polytope in (v, ω, t), solved exactly by :func:`cbf_gym.solvers.batched.project`
(daqp's answer in the single filter). Obstacle rows that cannot be the worst one at any input in the
box, and walls the whole box satisfies, are left out first: they are inactive at the optimum.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from cbf_gym.params import FALLBACK_REG as _EPS_REG
from oracles.batched_qp import FEAS_TOL, project

__all__ = ["BRAKE", "MAXIMIN", "NONE", "batched_maximin", "batched_worst_condition"]

NONE, MAXIMIN, BRAKE = 0, 1, 2  # fallback codes (FALLBACK_NAMES[code] is the single filter's string)
FALLBACK_NAMES = np.array(["", "maximin", "brake"])


def batched_worst_condition(u: NDArray[np.float64], a_hat: NDArray[np.float64], b_hat: NDArray[np.float64],
                            obstacle_rows: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Min over obstacle rows of â·u − b̂ per env (+inf without obstacles); ``worst_condition`` batched.

    Args:
        u: Inputs (N, 2).
        a_hat: Normalised rows (N, R, 2).
        b_hat: Normalised right-hand sides (N, R).
        obstacle_rows: Real obstacle rows (N, R).

    Returns:
        The worst normalised obstacle condition, shape (N,).
    """
    margin = a_hat[:, :, 0] * u[:, 0:1] + a_hat[:, :, 1] * u[:, 1:2] - b_hat
    return np.minimum.reduce(np.where(obstacle_rows, margin, np.inf), axis=1, initial=np.inf)


def batched_maximin(
    a_hat: NDArray[np.float64],
    b_hat: NDArray[np.float64],
    obstacle_rows: NDArray[np.bool_],
    wall_rows: NDArray[np.bool_],
    u_lower: NDArray[np.float64],
    u_upper: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.intp]]:
    """The maximin input of N worlds (walls hard); see the module docstring.

    Args:
        a_hat: Barrier rows normalised to ‖â‖ = 1 (as ``fallback._normalised``), shape (N, R, 2).
        b_hat: Their right-hand sides, shape (N, R).
        obstacle_rows: Real obstacle rows (soft, maximised), shape (N, R).
        wall_rows: Real wall rows (hard), shape (N, R).
        u_lower: Lower input bounds (2,) [m/s, rad/s].
        u_upper: Upper input bounds (2,) [m/s, rad/s].

    Returns:
        ``(u (N, 2), kind (N,))``: the inputs, always finite, and :data:`MAXIMIN` or :data:`BRAKE` per env.
    """
    n, r = b_hat.shape
    lo, hi = np.asarray(u_lower, dtype=np.float64), np.asarray(u_upper, dtype=np.float64)
    brake = np.minimum(np.maximum(np.zeros((n, 2)), lo), hi)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    centre = a_hat[:, :, 0] * mid[0] + a_hat[:, :, 1] * mid[1] - b_hat
    spread = np.abs(a_hat[:, :, 0]) * half[0] + np.abs(a_hat[:, :, 1]) * half[1]
    # t* ≤ min_i max_box(â_i·u − b̂_i): a row whose box minimum exceeds that bound is never the worst.
    upper = np.minimum.reduce(np.where(obstacle_rows, centre + spread, np.inf), axis=1, initial=np.inf)
    keep_obs = obstacle_rows & (centre - spread <= upper[:, None] + 1e-9)
    keep_wall = wall_rows & (centre - spread < 1e-7)
    has_obs = np.logical_or.reduce(obstacle_rows, axis=1)
    # rows of z = (v, ω, t): obstacles (â, −1), walls (â, 0), box ±e_v, ±e_ω, and −t ≥ 0 without obstacles
    A = np.zeros((n, r + 5, 3))
    A[:, :r, :2] = a_hat
    A[:, :r, 2] = np.where(obstacle_rows, -1.0, 0.0)
    A[:, r:r + 4, :2] = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    A[:, r + 4, 2] = -1.0
    b = np.zeros((n, r + 5))
    b[:, :r] = b_hat
    b[:, r:r + 4] = np.array([lo[0], -hi[0], lo[1], -hi[1]])
    valid = np.zeros((n, r + 5), dtype=bool)
    valid[:, :r] = keep_obs | keep_wall
    valid[:, r:r + 4] = True
    valid[:, r + 4] = ~has_obs
    c = np.zeros((n, 3))
    c[:, 2] = 1.0 / _EPS_REG
    # one merged phase: the answer is nearly always a vertex
    z, ok, _ = project(c, A, b, valid, FEAS_TOL, phases=((1, 2, 3),), want_active=False)
    ok &= has_obs | np.logical_or.reduce(wall_rows, axis=1)
    u = brake.copy()
    u[ok] = np.minimum(np.maximum(z[ok, :2], lo), hi)
    worst = batched_worst_condition(u, a_hat, b_hat, obstacle_rows)
    worst_brake = batched_worst_condition(brake, a_hat, b_hat, obstacle_rows)
    with np.errstate(invalid="ignore"):
        good = ok & (worst >= worst_brake - 1e-9)
    u[~good] = brake[~good]
    return u, np.where(good, MAXIMIN, BRAKE)
