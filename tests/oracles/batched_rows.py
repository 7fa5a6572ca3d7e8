"""Barrier terms, sampled-data tightening and QP rows for N worlds × (M obstacles + W walls) in one pass.

Pure numpy, the batched twins of ``oracles.certificates.point_barriers``,
``oracles.certificates.tightening``, :meth:`cbf_gym.core.qp.QPAssembler.assemble` (the barrier rows and
their box-redundancy test) and ``oracles.certificates.QuadraticCLF``, with the same formulas in
the same order so that each world's numbers equal the single path's. Rows are laid out obstacles first
(M columns), then walls (W columns); padded rows (mask ``False``) hold finite junk that every consumer
masks out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cbf_gym.params import REDUNDANT_MARGIN, TINY_GRADIENT

__all__ = [
    "BatchedBarrierTerms",
    "batched_clf",
    "batched_point_barriers",
    "batched_rows",
    "batched_tightening",
    "point_bounds",
]



@dataclass(frozen=True)
class BatchedBarrierTerms:
    """Barrier values and derivatives of N worlds, R = M + W rows each.

    Attributes:
        h: Barrier values [m² circles, m walls], shape (N, R).
        Lfh: Drift terms (0, minus any tightening ε), shape (N, R).
        Lgh: Input Lie derivatives, columns v and ω, shape (N, R, 2).
        dhdt: Explicit time derivatives from the obstacles' motion, shape (N, R).
        mask: Which rows are real, shape (N, R).
    """

    h: NDArray[np.float64]
    Lfh: NDArray[np.float64]
    Lgh: NDArray[np.float64]
    dhdt: NDArray[np.float64]
    mask: NDArray[np.bool_]

    def tightened(self, eps: NDArray[np.float64]) -> BatchedBarrierTerms:
        """The same terms with every condition tightened by ε (L_f h − ε), shape (N, R)."""
        return BatchedBarrierTerms(self.h, self.Lfh - eps, self.Lgh, self.dhdt, self.mask)


def batched_point_barriers(
    robot: NDArray[np.float64],
    lookahead: float,
    positions: NDArray[np.float64],
    velocities: NDArray[np.float64],
    safe_radii: NDArray[np.float64],
    obstacle_mask: NDArray[np.bool_],
    wall_normals: NDArray[np.float64],
    wall_offsets: NDArray[np.float64],
    wall_mask: NDArray[np.bool_],
    wall_radius: float,
) -> BatchedBarrierTerms:
    """Circle and wall barriers of the point l ahead of each rear axle (``point_barriers`` for N worlds).

    Args:
        robot: Rear-axle poses (x [m], y [m], θ [rad]), shape (N, 3).
        lookahead: l [m] (0 for the traditional centre-point CBF).
        positions: Obstacle centres, shape (N, M, 2) [m].
        velocities: Obstacle velocities, shape (N, M, 2) [m/s].
        safe_radii: r_i, shape (N, M) [m].
        obstacle_mask: Real obstacle rows, shape (N, M).
        wall_normals: Outward unit normals, shape (N, W, 2).
        wall_offsets: d_j [m], shape (N, W).
        wall_mask: Real wall rows, shape (N, W).
        wall_radius: Robot radius plus margin for the walls [m].

    Returns:
        The (N, M + W) terms, obstacles first.
    """
    n, m = safe_radii.shape
    w = wall_offsets.shape[1]
    c = np.cos(robot[:, 2])
    s = np.sin(robot[:, 2])
    cx = robot[:, 0] + lookahead * c
    cy = robot[:, 1] + lookahead * s
    gx = np.empty((n, m + w))
    gy = np.empty((n, m + w))
    h = np.empty((n, m + w))
    dhdt = np.zeros((n, m + w))
    dx = np.subtract(cx[:, None], positions[:, :, 0], out=gx[:, :m])
    dy = np.subtract(cy[:, None], positions[:, :, 1], out=gy[:, :m])
    h[:, :m] = dx * dx + dy * dy - safe_radii * safe_radii
    dhdt[:, :m] = -2.0 * (dx * velocities[:, :, 0] + dy * velocities[:, :, 1])
    gx[:, :m] *= 2.0
    gy[:, :m] *= 2.0
    if w:
        np.negative(wall_normals[:, :, 0], out=gx[:, m:])
        np.negative(wall_normals[:, :, 1], out=gy[:, m:])
        h[:, m:] = wall_offsets - (wall_normals[:, :, 0] * cx[:, None] + wall_normals[:, :, 1] * cy[:, None]) \
            - wall_radius
    Lgh = np.empty((n, m + w, 2))
    Lgh[:, :, 0] = gx * c[:, None] + gy * s[:, None]
    Lgh[:, :, 1] = gx * (-lookahead * s)[:, None] + gy * (lookahead * c)[:, None]
    mask = np.concatenate((obstacle_mask, wall_mask), axis=1)
    return BatchedBarrierTerms(h=h, Lfh=np.zeros((n, m + w)), Lgh=Lgh, dhdt=dhdt, mask=mask)


def batched_tightening(
    h: NDArray[np.float64],
    velocities: NDArray[np.float64],
    safe_radii: NDArray[np.float64],
    point_speed: float,
    point_accel: float,
    dt: float,
    alpha: float,
) -> NDArray[np.float64]:
    """Per-row tightening ε of the sampled-data CBF condition (``oracles.certificates.tightening``, batched).

    Args:
        h: Barrier values, obstacles then walls, shape (N, M + W).
        velocities: Obstacle velocities, shape (N, M, 2) [m/s].
        safe_radii: Obstacle safe radii, shape (N, M) [m].
        point_speed: Bound on the controlled point's speed [m/s].
        point_accel: Bound on its acceleration [m/s²].
        dt: Control period Δt [s].
        alpha: CBF gain α [1/s].

    Returns:
        ε per row [m²/s circles, m/s walls], shape (N, M + W).
    """
    m = safe_radii.shape[1]
    k = np.empty(h.shape)
    k.fill(0.5 * point_accel)
    if m:
        dist = np.sqrt(np.maximum(h[:, :m] + safe_radii * safe_radii, 0.0))
        reach = dist + (point_speed + np.hypot(velocities[:, :, 0], velocities[:, :, 1])) * dt
        k[:, :m] = reach * point_accel
    eps = k * dt - h * (1.0 / dt - alpha)
    np.maximum(eps, 0.0, out=eps)
    return eps


def point_bounds(lookahead: float, v_max: float, omega_max: float) -> tuple[float, float]:
    """Speed [m/s] and acceleration [m/s²] bounds of the point l ahead of the axle under a held (v, ω)."""
    speed = math.hypot(v_max, lookahead * omega_max)
    return speed, omega_max * speed


def batched_rows(
    terms: BatchedBarrierTerms, alpha: float, u_lower: NDArray[np.float64], u_upper: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Normalised QP rows â·u ≥ b̂ and which of them constrain (``QPAssembler.assemble``, batched).

    Args:
        terms: Barrier terms (N, R).
        alpha: CBF gain α [1/s].
        u_lower: Lower input bounds (2,).
        u_upper: Upper input bounds (2,).

    Returns:
        ``(a_hat (N, R, 2), b_hat (N, R), used (N, R))``; ``used`` is the mask minus the rows that every
        input in the box satisfies (those the single assembler gives l = −∞).
    """
    a = terms.Lgh
    b = terms.Lfh + terms.dhdt
    b += alpha * terms.h
    scale = np.sqrt(a[:, :, 0] * a[:, :, 0] + a[:, :, 1] * a[:, :, 1])
    np.maximum(scale, TINY_GRADIENT, out=scale)
    np.divide(1.0, scale, out=scale)
    a_hat = a * scale[:, :, None]
    b *= -scale
    mid = 0.5 * (u_lower + u_upper)
    half = 0.5 * (u_upper - u_lower)
    box_min = a_hat[:, :, 0] * mid[0] + a_hat[:, :, 1] * mid[1] \
        - (np.abs(a_hat[:, :, 0]) * half[0] + np.abs(a_hat[:, :, 1]) * half[1])
    used = terms.mask & (box_min < b + REDUNDANT_MARGIN)
    return a_hat, b, used


def batched_clf(
    P: NDArray[np.float64], robot: NDArray[np.float64], goal: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """V, L_fV (= 0) and L_gV of the quadratic CLF for N worlds (``QuadraticCLF.evaluate``, batched).

    Args:
        P: CLF weight (3, 3).
        robot: Rear-axle poses (N, 3) [m, m, rad].
        goal: Goal poses (N, 3) [m, m, rad].

    Returns:
        ``(V (N,), L_fV (N,), L_gV (N, 2))``.
    """
    e = robot - goal
    e[:, 2] = (e[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    Pe = e @ P.T
    grad = 2.0 * Pe
    c, s = np.cos(robot[:, 2]), np.sin(robot[:, 2])
    LgV = np.stack((grad[:, 0] * c + grad[:, 1] * s, grad[:, 2]), axis=1)
    V = np.einsum("ni,ni->n", e, Pe)
    return V, np.zeros_like(V), LgV
