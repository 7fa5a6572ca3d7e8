"""Numpy oracles of the paper's CLF and CBFs for one world (the engine's kernel, :mod:`cbf_gym.control.rows`).

Family by family, as the paper writes them: :func:`rear_axle_cbf` (the time-varying CBF on the robot centre ``l``
ahead of the rear axle, Section III-B), :func:`traditional_cbf` (Remark 2: the rear-axle point, no ω in L_g h),
:func:`wall_cbf` (half-planes), :func:`point_barriers` (all of them in one pass, through the chain rule),
:func:`tightening` (the sampled-data ε of :class:`~cbf_gym.CLFCBFQP` with ``sampled_data``) and
:class:`QuadraticCLF` (V = eᵀPe with the cross terms). Tests compare the kernel with these.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.kernel_consts import point_bounds
from cbf_gym.core.certificates import BarrierTerms, _as_obstacles
from cbf_gym.core.dynamics import wrap_angle
from cbf_gym.params import Params

__all__ = ["QuadraticCLF", "point_barriers", "pose_error", "rear_axle_cbf", "tightening", "traditional_cbf",
           "wall_cbf"]


def pose_error(state: NDArray[np.float64], goal: NDArray[np.float64]) -> NDArray[np.float64]:
    """Pose error e = (x − x_g [m], y − y_g [m], wrap(θ − θ_g) [rad]).

    The heading error is wrapped to [-π, π) so that a full turn is not counted as an error; the
    gradient is unaffected away from the wrap.
    """
    return np.array([state[0] - goal[0], state[1] - goal[1], wrap_angle(float(state[2] - goal[2]))])


class QuadraticCLF:
    """The paper's CLF V(x) = eᵀPe with x/θ and y/θ cross terms (eq. clf).

    Args:
        P: Symmetric positive-definite 3×3 weight.

    Example:
        >>> import numpy as np
        >>> from cbf_gym.params import ControllerParams
        >>> clf = QuadraticCLF(ControllerParams().P)
        >>> V, LfV, LgV = clf.evaluate(np.zeros(3), np.array([5.0, 4.0, 0.0]))
        >>> round(V, 3), LfV
        (17.5, 0.0)
    """

    def __init__(self, P: NDArray[np.float64]) -> None:
        P = np.asarray(P, dtype=np.float64)
        if P.shape != (3, 3) or not np.allclose(P, P.T) or np.linalg.eigvalsh(P).min() <= 0:
            raise ValueError("P must be a symmetric positive-definite 3x3 matrix")
        self.P = P

    def value(self, state: NDArray[np.float64], goal: NDArray[np.float64]) -> float:
        """V(x) [dimensionless]."""
        e = pose_error(state, goal)
        return float(e @ self.P @ e)

    def evaluate(
        self, state: NDArray[np.float64], goal: NDArray[np.float64]
    ) -> tuple[float, float, NDArray[np.float64]]:
        """V, L_fV and L_gV at ``state``.

        Args:
            state: Rear-axle pose (x [m], y [m], θ [rad]).
            goal: Goal pose of the rear axle (x [m], y [m], θ [rad]).

        Returns:
            ``(V, L_fV, L_gV)`` with L_fV = 0 (no drift) and L_gV of shape (2,) [1/s per unit of u].
        """
        e = pose_error(state, goal)
        grad = 2.0 * (self.P @ e)
        c, s = math.cos(state[2]), math.sin(state[2])
        LgV = np.array([grad[0] * c + grad[1] * s, grad[2]])
        return float(e @ self.P @ e), 0.0, LgV


def rear_axle_cbf(
    state: NDArray[np.float64],
    lookahead: float,
    positions: NDArray[np.float64],
    velocities: NDArray[np.float64],
    safe_radii: NDArray[np.float64],
) -> BarrierTerms:
    """The paper's time-varying CBF on the robot centre ``l`` ahead of the rear axle.

    h_i = ‖p + l(cos θ, sin θ) − z_i(t)‖² − r_i², with Δ = centre − z_i:
    L_g h_i = (2Δ·(cos θ, sin θ), 2lΔ·(−sin θ, cos θ)) and ∂h_i/∂t = −2Δ·ż_i.

    Args:
        state: Rear-axle pose (x [m], y [m], θ [rad]).
        lookahead: l [m].
        positions: Obstacle centres z_i, shape (N, 2) [m].
        velocities: Obstacle velocities ż_i, shape (N, 2) [m/s].
        safe_radii: r_i = r_robot + r_obstacle (+ any margin), shape (N,) [m].

    Returns:
        The N barriers' terms.
    """
    positions, velocities, safe_radii = _as_obstacles(positions, velocities, safe_radii)
    c, s = math.cos(state[2]), math.sin(state[2])
    dx = state[0] + lookahead * c - positions[:, 0]
    dy = state[1] + lookahead * s - positions[:, 1]
    h = dx * dx + dy * dy - safe_radii * safe_radii
    Lgh = np.empty((h.shape[0], 2))
    Lgh[:, 0] = 2.0 * (dx * c + dy * s)
    Lgh[:, 1] = 2.0 * lookahead * (dy * c - dx * s)
    dhdt = -2.0 * (dx * velocities[:, 0] + dy * velocities[:, 1])
    return BarrierTerms(h=h, Lfh=np.zeros_like(h), Lgh=Lgh, dhdt=dhdt)


def traditional_cbf(
    state: NDArray[np.float64],
    positions: NDArray[np.float64],
    velocities: NDArray[np.float64],
    safe_radii: NDArray[np.float64],
) -> BarrierTerms:
    """The centre-point CBF of Remark 2: the rear-axle point is treated as the disc centre.

    h_i = ‖p − z_i(t)‖² − r_i²; L_g h_i = (2Δ·(cos θ, sin θ), 0): ω never appears.

    Args:
        state: Rear-axle pose (x [m], y [m], θ [rad]).
        positions: Obstacle centres, shape (N, 2) [m].
        velocities: Obstacle velocities, shape (N, 2) [m/s].
        safe_radii: r_i, shape (N,) [m].

    Returns:
        The N barriers' terms.
    """
    return rear_axle_cbf(state, 0.0, positions, velocities, safe_radii)


def wall_cbf(
    state: NDArray[np.float64],
    lookahead: float,
    normals: NDArray[np.float64],
    offsets: NDArray[np.float64],
    radius: float,
) -> BarrierTerms:
    """Half-plane barriers keeping the robot disc inside walls ``n_j·c ≤ d_j``.

    h_j = d_j − n_j·c − r with c the robot centre (linear, so α·h is in metres); with
    c = p + l(cos θ, sin θ): L_g h_j = (−n_j·(cos θ, sin θ), −l n_j·(−sin θ, cos θ)).

    Args:
        state: Rear-axle pose (x [m], y [m], θ [rad]).
        lookahead: l [m].
        normals: Outward unit normals n_j, shape (W, 2).
        offsets: d_j [m], shape (W,).
        radius: Robot radius (plus any margin) [m].

    Returns:
        The W wall barriers' terms (static: ∂h/∂t = 0).
    """
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 2)
    offsets = np.asarray(offsets, dtype=np.float64).reshape(-1)
    c, s = math.cos(state[2]), math.sin(state[2])
    cx, cy = state[0] + lookahead * c, state[1] + lookahead * s
    h = offsets - normals[:, 0] * cx - normals[:, 1] * cy - radius
    Lgh = np.empty((h.shape[0], 2))
    Lgh[:, 0] = -(normals[:, 0] * c + normals[:, 1] * s)
    Lgh[:, 1] = -lookahead * (normals[:, 1] * c - normals[:, 0] * s)
    zeros = np.zeros_like(h)
    return BarrierTerms(h=h, Lfh=zeros, Lgh=Lgh, dhdt=zeros.copy())


def point_barriers(
    state: NDArray[np.float64],
    lookahead: float,
    positions: NDArray[np.float64],
    velocities: NDArray[np.float64],
    safe_radii: NDArray[np.float64],
    wall_normals: NDArray[np.float64] | None = None,
    wall_offsets: NDArray[np.float64] | None = None,
    wall_radius: float = 0.0,
) -> BarrierTerms:
    """Circle and wall barriers of the point ``l`` ahead of the rear axle, in one vectorised pass.

    The same barriers as :func:`rear_axle_cbf` (``lookahead = l``) or :func:`traditional_cbf`
    (``lookahead = 0``) followed by :func:`wall_cbf`, computed through the chain rule on the
    controlled point c = p + l(cos θ, sin θ): with ċ = J(θ)u, J = [[cos θ, −l sin θ], [sin θ, l cos θ]],
    every barrier has L_g h = ∇_c h · J and ∂h/∂t = −∇_c h · ż (walls do not move). This is the
    filter's per-step path; the per-family functions above are its reference.

    Args:
        state: Rear-axle pose (x [m], y [m], θ [rad]).
        lookahead: l [m] (0 for the traditional centre-point CBF).
        positions: Obstacle centres, shape (N, 2) [m].
        velocities: Obstacle velocities, shape (N, 2) [m/s].
        safe_radii: r_i, shape (N,) [m].
        wall_normals: Outward unit wall normals, shape (W, 2), or ``None``.
        wall_offsets: d_j [m], shape (W,), or ``None``.
        wall_radius: Robot radius plus margin for the walls [m].

    Returns:
        Terms of the N obstacle barriers, then the W wall barriers.
    """
    th = state[2]
    c, s = math.cos(th), math.sin(th)
    centre = np.array([state[0] + lookahead * c, state[1] + lookahead * s])
    n = positions.shape[0]
    w = 0 if wall_normals is None else wall_normals.shape[0]
    grad = np.empty((n + w, 2))
    h = np.empty(n + w)
    delta = np.subtract(centre, positions, out=grad[:n])
    np.einsum("ij,ij->i", delta, delta, out=h[:n])
    h[:n] -= safe_radii * safe_radii
    dhdt = np.zeros(n + w)
    np.einsum("ij,ij->i", delta, velocities, out=dhdt[:n])
    dhdt[:n] *= -2.0
    grad[:n] *= 2.0
    if w:
        np.negative(wall_normals, out=grad[n:])
        h[n:] = wall_offsets - wall_normals @ centre - wall_radius
    jac = np.array([[c, -lookahead * s], [s, lookahead * c]])
    return BarrierTerms(h=h, Lfh=np.zeros(n + w), Lgh=grad @ jac, dhdt=dhdt)


def tightening(params: Params, lookahead: float, h: NDArray[np.float64], velocities: NDArray[np.float64],
               safe_radii: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per-row tightening ε_i of the sampled-data CBF condition (obstacles first, then walls).

    With u held over Δt and obstacles at constant velocity, h(t₀ + τ) ≥ h₀ + ḣ₀τ − kτ², where k = ‖Δ‖_max·a for a
    circle (‖Δ‖_max = ‖Δ(t₀)‖ + (point speed + obstacle speed)·Δt) and k = ½a for a wall, a the controlled point's
    acceleration bound; with ḣ₀ ≥ −αh₀ + ε this stays ≥ 0 on [0, Δt] for ε = max(0, k·Δt − h₀·(1/Δt − α)).
    """
    dt, alpha = params.sim.dt, params.controller.alpha
    speed, accel = point_bounds(lookahead, params.robot.v_max, params.robot.omega_max)
    n = safe_radii.shape[0]
    k = np.full(h.shape[0], 0.5 * accel)
    if n:
        dist = np.sqrt(np.maximum(h[:n] + safe_radii * safe_radii, 0.0))
        k[:n] = (dist + (speed + np.hypot(velocities[:, 0], velocities[:, 1])) * dt) * accel
    return np.maximum(k * dt - h * (1.0 / dt - alpha), 0.0)
