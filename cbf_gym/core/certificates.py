"""The barrier data the QP takes, the arena's walls, and the high-order CBF of Remark 3 (numpy).

Every barrier satisfies the condition

    L_f h + L_g h · u + ∂h/∂t + α · h ≥ 0,

held as :class:`BarrierTerms`. The paper's CBFs (on the robot centre ``l`` ahead of the rear axle, Section III-B;
the centre-point CBF of Remark 2 with l = 0; the walls) and the CLF are computed by the engine's compiled kernel,
:mod:`cbf_gym.control.rows`, their one implementation; their numpy forms, family by family, are the tests' oracle
(``tests/oracles/certificates.py``). Here: :func:`hocbf_fixed_speed`, the second-order CBF of Remark 3 with the
linear speed fixed, which the engine does not run (only :class:`~cbf_gym.CLFCBFQP` does, for the paper's comparison).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["BarrierTerms", "Walls", "hocbf_fixed_speed"]


@dataclass(frozen=True)
class Walls:
    """Half-plane walls ``n_j·c ≤ d_j`` on the robot centre c.

    Attributes:
        normals: Outward unit normals, shape (W, 2).
        offsets: d_j [m], shape (W,).
    """

    normals: NDArray[np.float64]
    offsets: NDArray[np.float64]

    @staticmethod
    def box(x_min: float, x_max: float, y_min: float, y_max: float) -> Walls:
        """The four walls of the rectangle [x_min, x_max] × [y_min, y_max] [m]."""
        if not (x_min < x_max and y_min < y_max):
            raise ValueError(f"arena must have x_min < x_max and y_min < y_max, got "
                             f"{(x_min, x_max, y_min, y_max)}")
        normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        offsets = np.array([x_max, -x_min, y_max, -y_min], dtype=np.float64)
        return Walls(normals, offsets)

    def __len__(self) -> int:
        return int(self.offsets.shape[0])



@dataclass(frozen=True)
class BarrierTerms:
    """Values and derivatives of N barriers at one state and time.

    Attributes:
        h: Barrier values h_i [m²] (ψ₁ for the HOCBF [m²/s]), shape (N,).
        Lfh: Drift Lie derivatives L_f h_i, shape (N,).
        Lgh: Input Lie derivatives L_g h_i, shape (N, 2), columns for v and ω.
        dhdt: Explicit time derivatives ∂h_i/∂t from the obstacles' motion, shape (N,).
    """

    h: NDArray[np.float64]
    Lfh: NDArray[np.float64]
    Lgh: NDArray[np.float64]
    dhdt: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.h.shape[0])

    def constraint(self, alpha: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Rows ``a_i·u ≥ b_i`` of the CBF condition with gain ``alpha`` [1/s].

        Returns:
            ``(a, b)`` with ``a = L_g h`` (N, 2) and ``b = −(L_f h + ∂h/∂t + α h)`` (N,).
        """
        return self.Lgh, -(self.Lfh + self.dhdt + alpha * self.h)

    @staticmethod
    def concatenate(*parts: BarrierTerms) -> BarrierTerms:
        """Stack several barrier sets (for example obstacles then walls) into one."""
        return BarrierTerms(
            h=np.concatenate([p.h for p in parts]),
            Lfh=np.concatenate([p.Lfh for p in parts]),
            Lgh=np.concatenate([p.Lgh for p in parts]).reshape(-1, 2),
            dhdt=np.concatenate([p.dhdt for p in parts]),
        )

    @staticmethod
    def empty() -> BarrierTerms:
        """A set of zero barriers."""
        return BarrierTerms(np.zeros(0), np.zeros(0), np.zeros((0, 2)), np.zeros(0))


def _as_obstacles(
    positions: NDArray[np.float64], velocities: NDArray[np.float64], safe_radii: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    return (
        np.asarray(positions, dtype=np.float64).reshape(-1, 2),
        np.asarray(velocities, dtype=np.float64).reshape(-1, 2),
        np.asarray(safe_radii, dtype=np.float64).reshape(-1),
    )


def hocbf_fixed_speed(
    state: NDArray[np.float64],
    speed: float,
    alpha1: float,
    positions: NDArray[np.float64],
    velocities: NDArray[np.float64],
    safe_radii: NDArray[np.float64],
) -> BarrierTerms:
    """Second-order CBF of Remark 3 with the linear speed fixed at ``speed``.

    With v fixed, f = (v cos θ, v sin θ, 0), g = (0, 0, 1) and h = ‖p − z‖² − r² has relative degree
    two. The returned barrier is ψ₁ = ḣ + α₁h = 2Δ·(s − ż) + α₁h with s = v(cos θ, sin θ); its
    condition ``L_fψ₁ + L_gψ₁·ω + ∂ψ₁/∂t + α₂ψ₁ ≥ 0`` is affine in ω. Obstacles are assumed to
    move at constant velocity over the step (z̈ = 0). The v column of L_g is zero: the QP fixes v.

    Args:
        state: Rear-axle pose (x [m], y [m], θ [rad]).
        speed: The fixed v [m/s].
        alpha1: First-order gain α₁ [1/s].
        positions: Obstacle centres, shape (N, 2) [m].
        velocities: Obstacle velocities, shape (N, 2) [m/s].
        safe_radii: r_i, shape (N,) [m].

    Returns:
        Terms of ψ₁ for the N obstacles.
    """
    positions, velocities, safe_radii = _as_obstacles(positions, velocities, safe_radii)
    c, s = math.cos(state[2]), math.sin(state[2])
    dx = state[0] - positions[:, 0]
    dy = state[1] - positions[:, 1]
    sx, sy = speed * c, speed * s
    rvx, rvy = sx - velocities[:, 0], sy - velocities[:, 1]
    h = dx * dx + dy * dy - safe_radii * safe_radii
    psi = 2.0 * (dx * rvx + dy * rvy) + alpha1 * h
    Lf = 2.0 * (sx * rvx + sy * rvy) + 2.0 * alpha1 * (dx * sx + dy * sy)
    dt_term = -2.0 * (velocities[:, 0] * rvx + velocities[:, 1] * rvy) - 2.0 * alpha1 * (
        dx * velocities[:, 0] + dy * velocities[:, 1]
    )
    Lgh = np.zeros((h.shape[0], 2))
    Lgh[:, 1] = 2.0 * speed * (dy * c - dx * s)
    return BarrierTerms(h=psi, Lfh=Lf, Lgh=Lgh, dhdt=dt_term)
