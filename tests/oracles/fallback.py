"""What the safety filter executes when its QP is infeasible or the solver fails. Pure numpy + daqp.

:func:`maximin_action` solves the small QP

    max t   s.t.   â_i·u − b̂_i ≥ t  (every obstacle barrier, rows normalised: ‖â_i‖ = 1),
                   â_j·u ≥ b̂_j       (every wall barrier, kept hard),
                   u in the input box,

i.e. the input that violates the worst obstacle CBF condition least, measured as a distance in input
space, with a tiny ε-regularisation towards braking so the answer is unique. The braking input
(0, 0) is feasible for this problem whenever it satisfies the walls, so the answer is never worse
than braking on the worst obstacle condition; when even the walls cannot be satisfied the filter
brakes.
"""

from __future__ import annotations

from dataclasses import dataclass

import daqp
import numpy as np
from numpy.typing import NDArray

from cbf_gym.core.certificates import BarrierTerms
from cbf_gym.params import FALLBACK_REG as _EPS_REG

__all__ = ["FallbackResult", "maximin_action", "worst_condition"]



@dataclass(frozen=True)
class FallbackResult:
    """Outcome of the fallback.

    Attributes:
        u: Input to execute (v [m/s], ω [rad/s]), always finite.
        kind: ``"maximin"`` or ``"brake"`` (the latter when the maximin problem failed).
        worst_margin: The worst normalised obstacle condition â·u − b̂ at ``u`` (negative: violated).
    """

    u: NDArray[np.float64]
    kind: str
    worst_margin: float


def _normalised(terms: BarrierTerms, alpha: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    a, b = terms.constraint(alpha)
    norm = np.maximum(np.hypot(a[:, 0], a[:, 1]), 1e-12)
    return a / norm[:, None], b / norm


def worst_condition(u: NDArray[np.float64], terms: BarrierTerms, alpha: float) -> float:
    """min_i (â_i·u − b̂_i) over the barriers in ``terms`` (+inf when there are none)."""
    if len(terms) == 0:
        return float("inf")
    a, b = _normalised(terms, alpha)
    return float((a @ u - b).min())


def maximin_action(
    obstacles: BarrierTerms,
    walls: BarrierTerms,
    alpha: float,
    u_lower: NDArray[np.float64],
    u_upper: NDArray[np.float64],
) -> FallbackResult:
    """The input that maximises the worst obstacle CBF condition, walls hard (see module doc).

    Args:
        obstacles: Obstacle barrier terms (soft, maximised).
        walls: Wall barrier terms (hard).
        alpha: CBF gain α [1/s].
        u_lower: Lower input bounds [m/s, rad/s].
        u_upper: Upper input bounds [m/s, rad/s].

    Returns:
        The fallback input, never NaN.
    """
    brake = np.clip(np.zeros(2), u_lower, u_upper)
    if len(obstacles) == 0 and len(walls) == 0:
        return FallbackResult(brake, "brake", float("inf"))
    ao, bo = _normalised(obstacles, alpha) if len(obstacles) else (np.zeros((0, 2)), np.zeros(0))
    aw, bw = _normalised(walls, alpha) if len(walls) else (np.zeros((0, 2)), np.zeros(0))
    # Variables z = (v, ω, t): min ½ε(‖u‖² + t²) − t.
    H = np.diag([_EPS_REG, _EPS_REG, _EPS_REG])
    f = np.array([0.0, 0.0, -1.0])
    A = np.vstack([np.c_[ao, -np.ones(len(ao))], np.c_[aw, np.zeros(len(aw))]])
    lo = np.concatenate([u_lower, [-1e30], bo, bw])
    hi = np.concatenate([u_upper, [1e30], np.full(len(bo) + len(bw), 1e30)])
    if len(obstacles) == 0:
        A = np.vstack([A, [0.0, 0.0, 1.0]])  # no obstacle: bound t so the problem stays bounded
        lo = np.append(lo, -1e30)
        hi = np.append(hi, 0.0)
    sense = np.zeros(lo.shape[0], dtype=np.intc)
    sense[:2][u_lower == u_upper] = 5
    z, _, flag, _ = daqp.solve(H, f, np.ascontiguousarray(A), hi, lo, sense)
    z = np.asarray(z, dtype=np.float64)
    if flag in (1, 2) and np.all(np.isfinite(z)):
        u = np.clip(z[:2], u_lower, u_upper)
        worst = worst_condition(u, obstacles, alpha)
        # Guard the "never worse than braking" promise against round-off.
        if worst >= worst_condition(brake, obstacles, alpha) - 1e-9:
            return FallbackResult(u, "maximin", worst)
    return FallbackResult(brake, "brake", worst_condition(brake, obstacles, alpha))
