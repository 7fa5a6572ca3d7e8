"""Oracle: clearance of the robot disc *during* a control step, on the true geometry (pure numpy, one world).

The production sweep is compiled (:mod:`cbf_gym.envs.step_kernels`, both envs); this scalar copy, formula by
formula, checks it.

Over one zero-order-hold step the robot centre (``l`` ahead of the rear axle) follows a circular arc
and each obstacle moves on the straight chord from its position at the step's start to its position
at the step's end. That chord is the obstacle's true path for every built-in motion model: obstacle
motion is sampled at the control rate (:mod:`cbf_gym.world.obstacles`), each obstacle holding its velocity
over the step, and bounces, corners and stops happen only at step boundaries. (A user-defined model
that changes velocity inside a step is seen on its chord.) Relative to the robot, each obstacle then
sweeps a curve whose distance to the origin we minimise in closed form on chords:

* :func:`closest_approach` — min over τ ∈ [0, 1] of |a + τb|, exact for linear relative motion, so
  an obstacle that passes through the robot within one step is never missed, however fast;
* :func:`arc_deviation` — a bound on how far the centre's arc strays from its chord, L·|Δθ|/8 (the
  interpolation error of a curve whose second derivative has norm L·|Δθ|, L the arc length);
* :func:`swept_clearance` — the refinement used near contact: the arc cut into ``pieces`` exact
  sample points, chords between them, error at most ``arc_deviation / pieces²``.

Example:
    >>> import numpy as np
    >>> # An obstacle moving from 2 m behind to 2 m ahead, 1 m to the side: both ends are √5 m away.
    >>> float(closest_approach(np.array([1.0 - 2.0j]), np.array([4.0j]))[0])
    1.0
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cbf_gym.core.dynamics import robot_centre
from oracles.dynamics import step_exact

__all__ = ["arc_deviation", "closest_approach", "pieces_for", "step_clearance", "swept_clearance",
           "swept_wall_clearance"]

Complex = NDArray[np.complex128]
_TINY = 1e-300  # keeps −(a·b)/|b|² finite (0) when an obstacle does not move relative to the robot
_MAX_PIECES = 256
SWEEP_TOLERANCE = 1e-5  # [m] as cbf_gym.envs.step_kernels.SWEEP_TOLERANCE (the oracle's own copy)


def closest_approach(a: Complex, b: Complex) -> NDArray[np.float64]:
    """Smallest |a + τb| over τ ∈ [0, 1], element-wise.

    Args:
        a: Relative positions at the chord's start, complex (N,) [m].
        b: Relative displacements along the chord, complex (N,) [m].

    Returns:
        Closest distances (N,) [m].
    """
    ab = (a.conjugate() * b).real
    bb = (b.conjugate() * b).real
    tau = np.minimum(np.maximum(-ab / (bb + _TINY), 0.0), 1.0)
    return np.abs(a + tau * b)


def arc_deviation(v: float, omega: float, dt: float, lookahead: float) -> float:
    """Largest distance between the centre's arc over one step and its chord [m].

    Args:
        v: Linear speed [m/s].
        omega: Turn rate [rad/s].
        dt: Step [s].
        lookahead: l [m].

    Returns:
        ``hypot(v, l·ω)·dt · |ω·dt| / 8``; zero when driving straight.
    """
    return math.hypot(v, lookahead * omega) * dt * abs(omega * dt) / 8.0


def pieces_for(deviation: float, tolerance: float) -> int:
    """Number of chords that bring the arc-to-chord error below ``tolerance`` [m] (at least 1)."""
    if deviation <= tolerance:
        return 1
    return min(_MAX_PIECES, math.ceil(math.sqrt(deviation / tolerance)))


def _centres(state: NDArray[np.float64], v: float, omega: float, dt: float, lookahead: float,
             pieces: int) -> Complex:
    """Exact robot centres at τ = k/pieces, k = 0 … pieces, as complex numbers [m]."""
    out = np.empty(pieces + 1, dtype=np.complex128)
    u = (v, omega)
    for k in range(pieces + 1):
        s = step_exact(state, u, dt * k / pieces) if k else state
        c = robot_centre(s, lookahead)
        out[k] = complex(c[0], c[1])
    return out


def swept_clearance(state: NDArray[np.float64], v: float, omega: float, dt: float, lookahead: float,
                    robot_radius: float, z0: Complex, z1: Complex, radii: NDArray[np.float64],
                    pieces: int) -> NDArray[np.float64]:
    """Smallest signed clearance to each obstacle over one step, the arc cut into ``pieces`` chords.

    Args:
        state: Rear-axle pose at the step's start (x [m], y [m], θ [rad]).
        v: Linear speed held over the step [m/s].
        omega: Turn rate held over the step [rad/s].
        dt: Step [s].
        lookahead: l [m].
        robot_radius: [m].
        z0: Obstacle centres at the step's start, complex (N,) [m].
        z1: Obstacle centres at the step's end, complex (N,) [m].
        radii: Obstacle radii (N,) [m].
        pieces: Number of chords (error ≤ ``arc_deviation(...) / pieces²``).

    Returns:
        min over the step of ‖centre − z_i‖ − (r_robot + r_i), shape (N,) [m].
    """
    taus = np.linspace(0.0, 1.0, pieces + 1)[:, None]
    centres = _centres(state, v, omega, dt, lookahead, pieces)[:, None]
    rel = z0[None, :] + taus * (z1 - z0)[None, :] - centres  # (pieces + 1, N)
    dist = closest_approach(rel[:-1], rel[1:] - rel[:-1]).min(axis=0)
    return dist - robot_radius - radii


def swept_wall_clearance(state: NDArray[np.float64], v: float, omega: float, dt: float, lookahead: float,
                         robot_radius: float, normals: NDArray[np.float64], offsets: NDArray[np.float64],
                         pieces: int) -> NDArray[np.float64]:
    """Smallest signed clearance ``d_j − n_j·c − r`` to each wall over one step.

    A wall's clearance is linear in the centre, so its minimum over each chord is at a sample point.

    Args:
        state: Rear-axle pose at the step's start (x [m], y [m], θ [rad]).
        v: Linear speed [m/s].
        omega: Turn rate [rad/s].
        dt: Step [s].
        lookahead: l [m].
        robot_radius: [m].
        normals: Outward unit normals (W, 2).
        offsets: d_j (W,) [m].
        pieces: Number of chords (error ≤ ``arc_deviation(...) / pieces²``).

    Returns:
        Clearances (W,) [m].
    """
    c = _centres(state, v, omega, dt, lookahead, pieces)
    dots = np.outer(c.real, normals[:, 0]) + np.outer(c.imag, normals[:, 1])  # (pieces + 1, W)
    return (offsets[None, :] - dots).min(axis=0) - robot_radius


def step_clearance(state: NDArray[np.float64], u: NDArray[np.float64], dt: float, lookahead: float,
                   robot_radius: float, obs_start: NDArray[np.float64], obs_end: NDArray[np.float64],
                   radii: NDArray[np.float64], substeps: int = 10) -> NDArray[np.float64]:
    """Smallest signed clearance to each obstacle over one held-control step, sampled at ``substeps`` + 1 instants.

    The robot follows its exact arc; obstacles move linearly from ``obs_start`` to ``obs_end`` (the former
    ``simulate``'s check: a coarse, independent reference).

    Returns:
        Per-obstacle minimum of ‖centre − z_i‖ − (r_robot + r_i) over the samples [m], shape (N,).
    """
    best = np.full(radii.shape[0], np.inf)
    for k in range(substeps + 1):
        tau = k / substeps
        s = step_exact(state, u, tau * dt) if k else state
        c = robot_centre(s, lookahead)
        z = obs_start + tau * (obs_end - obs_start)
        d = np.hypot(c[0] - z[:, 0], c[1] - z[:, 1]) - (robot_radius + radii)
        best = np.minimum(best, d)
    return best
