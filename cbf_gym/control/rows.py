"""The QP's rows, compiled (numba): the paper's CBF rows with their sampled-data tightening, and the CLF's terms.

One implementation, read by every solver: the engine's exact 2-variable QP (:mod:`cbf_gym.control.compiled_filter`)
calls :func:`world_rows` and :func:`clf_terms` per world, and :class:`~cbf_gym.CLFCBFQP` (daqp, OSQP) takes the same
rows from :func:`rows_kernel`. The numpy formulas, family by family as the paper writes them, are the tests' oracle
(``tests/oracles/certificates.py``, ``tests/oracles/batched_rows.py``).

**Barriers** on the point c = p + l(cos θ, sin θ) ahead of the rear axle (l = 0: the centre-point CBF of Remark 2),
with ċ = J(θ)u, J = [[cos θ, −l sin θ], [sin θ, l cos θ]]:

* obstacle i, safe radius r_i = r_obstacle + r_robot (+ margin): h = ‖c − z_i‖² − r_i², ∇_c h = 2(c − z_i),
  ∂h/∂t = −∇_c h·ż_i (ż_i held over the step);
* wall n·c ≤ d: h = d − n·c − r_robot (− margin), ∇_c h = −n, ∂h/∂t = 0;
* L_g h = ∇_c h·J, L_f h = 0 (no drift), less the **sampled-data tightening** ε = max(0, k·Δt − h·(1/Δt − α)) when
  asked (k = (‖c − z_i‖ + (point speed + ‖ż_i‖)·Δt)·a for a circle, ½a for a wall, a the point's acceleration
  bound): then h ≥ 0 at a step's start keeps h ≥ 0 throughout it under the held input.

The row L_f h + L_g h·u + ∂h/∂t + αh ≥ 0 is handed to solvers normalised, â·u ≥ b̂ with â = L_g h/‖L_g h‖ and
b̂ = −(L_f h + ∂h/∂t + αh)/‖L_g h‖, and marked unused where every input of the box satisfies it.

**CLF** V = eᵀPe on the pose error e = (x − x_g, y − y_g, wrap(θ − θ_g)), with the x/θ and y/θ cross terms of P:
L_f V = 0 and L_g V = (2(Pe)_x cos θ + 2(Pe)_y sin θ, 2(Pe)_θ).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["TERMS", "clf_terms", "rows_kernel", "world_rows"]

F64 = NDArray[np.float64]
B = NDArray[np.bool_]

TERMS = ("h", "Lfh", "Lgh_v", "Lgh_w", "dhdt")
"""The columns of :func:`world_rows`' raw ``terms`` (a row's h, L_f h with the tightening, L_g h and ∂h/∂t)."""


@njit(cache=True, nogil=True, error_model="numpy")
def world_rows(kc: np.void, x: float, y: float, th: float, positions: F64, velocities: F64, radii: F64,
               obstacle_mask: B, wall_normals: F64, wall_offsets: F64, wall_mask: B, terms: F64, a_hat: F64,
               b_hat: F64, used: B) -> float:
    """The rows of one world (obstacles, then walls), written in place.

    Args:
        kc: The :data:`~cbf_gym.control.kernel_consts.FILTER_CONSTS` record (``consts[0]``).
        x: Rear-axle x [m].
        y: Rear-axle y [m].
        th: Heading θ [rad].
        positions: Obstacle centres (M, 2) [m].
        velocities: Their velocities held over the step (M, 2) [m/s].
        radii: Their radii (M,) [m].
        obstacle_mask: Real obstacle rows (M,).
        wall_normals: Outward unit wall normals (W, 2).
        wall_offsets: Wall offsets d (W,) [m].
        wall_mask: Real wall rows (W,).
        terms: Written: the raw terms (R, 5), columns :data:`TERMS`, R = M + W.
        a_hat: Written: the normalised rows â (R, 2).
        b_hat: Written: their right-hand sides b̂ (R,).
        used: Written: real rows the box does not satisfy everywhere (R,).

    Returns:
        The smallest h of a real row (+inf without one) [m² obstacles, m walls].
    """
    lk, rad, speed, accel, dt, alpha = kc.lookahead, kc.radius, kc.point_speed, kc.point_accel, kc.dt, kc.alpha
    tgrad, red = kc.tiny_gradient, kc.redundant
    vmax, wmax = kc.v_max, kc.omega_max
    m = radii.shape[0]
    inv = 1.0 / dt - alpha
    c = math.cos(th)
    s = math.sin(th)
    cx = x + lk * c
    cy = y + lk * s
    ls, lc = -lk * s, lk * c
    hmin = math.inf
    for j in range(m + wall_offsets.shape[0]):
        if j < m:
            safe = radii[j] + rad
            vx, vy = velocities[j, 0], velocities[j, 1]
            dx = cx - positions[j, 0]
            dy = cy - positions[j, 1]
            h = dx * dx + dy * dy - safe * safe
            dhdt = -2.0 * (dx * vx + dy * vy)
            gx, gy = 2.0 * dx, 2.0 * dy
            k = (math.sqrt(max(h + safe * safe, 0.0)) + (speed + math.hypot(vx, vy)) * dt) * accel
            real = obstacle_mask[j]
        else:
            nx, ny = wall_normals[j - m, 0], wall_normals[j - m, 1]
            gx, gy = -nx, -ny
            h = wall_offsets[j - m] - (nx * cx + ny * cy) - rad
            dhdt = 0.0
            k = 0.5 * accel
            real = wall_mask[j - m]
        lfh = 0.0
        if kc.sampled:
            lfh = 0.0 - max(k * dt - h * inv, 0.0)
        av = gx * c + gy * s
        aw = gx * ls + gy * lc
        terms[j, 0], terms[j, 1], terms[j, 2], terms[j, 3], terms[j, 4] = h, lfh, av, aw, dhdt
        b = lfh + dhdt
        b += alpha * h
        sc = 1.0 / max(math.sqrt(av * av + aw * aw), tgrad)
        av *= sc
        aw *= sc
        b *= -sc
        a_hat[j, 0] = av
        a_hat[j, 1] = aw
        b_hat[j] = b
        box_min = -(abs(av) * vmax + abs(aw) * wmax)  # the box is symmetric: its centre is 0
        used[j] = real and box_min < b + red
        if real:
            hmin = min(hmin, h)
    return hmin


@njit(cache=True, nogil=True, error_model="numpy")
def clf_terms(kc: np.void, x: float, y: float, th: float, gx: float, gy: float, gth: float) -> tuple[float, float,
                                                                                                        float]:
    """The CLF's V and L_g V = (∂V/∂v, ∂V/∂ω) at pose (x, y, θ) for the goal (gx, gy, gθ) (L_f V = 0)."""
    ex, ey = x - gx, y - gy
    et = (th - gth + math.pi) % (2.0 * math.pi) - math.pi
    pe0 = kc.p00 * ex + kc.p01 * ey + kc.p02 * et
    pe1 = kc.p01 * ex + kc.p11 * ey + kc.p12 * et
    pe2 = kc.p02 * ex + kc.p12 * ey + kc.p22 * et
    return ex * pe0 + ey * pe1 + et * pe2, 2.0 * (pe0 * math.cos(th) + pe1 * math.sin(th)), 2.0 * pe2


@njit(cache=True, nogil=True, error_model="numpy")
def rows_kernel(robot: F64, goal: F64, positions: F64, velocities: F64, radii: F64, obstacle_mask: B,
                wall_normals: F64, wall_offsets: F64, wall_mask: B, consts: NDArray[np.void], with_clf: bool,
                terms: F64, a_hat: F64, b_hat: F64, used: B, min_h: F64, clf: F64) -> None:
    """The rows of N worlds (:func:`world_rows`), and with ``with_clf`` the CLF's (V, L_gV) into ``clf`` (N, 3).

    Shapes as :func:`~cbf_gym.control.compiled_filter.onestep_kernel`'s; ``terms`` (N, R, 5), ``a_hat`` (N, R, 2),
    ``b_hat`` and ``used`` (N, R), ``min_h`` (N,) are written.
    """
    kc = consts[0]
    for e in range(radii.shape[0]):
        x, y, th = robot[e, 0], robot[e, 1], robot[e, 2]
        min_h[e] = world_rows(kc, x, y, th, positions[e], velocities[e], radii[e], obstacle_mask[e],
                              wall_normals[e], wall_offsets[e], wall_mask[e], terms[e], a_hat[e], b_hat[e], used[e])
        if with_clf:
            clf[e, 0], clf[e, 1], clf[e, 2] = clf_terms(kc, x, y, th, goal[e, 0], goal[e, 1], goal[e, 2])
