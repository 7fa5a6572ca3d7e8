"""Oracle: the unicycle model (the paper's eq. 1) and its exact step in numpy, and a Runge-Kutta reference.

Production steps the compiled :func:`cbf_gym.control.plan_geometry.arc` (the env and the horizon layer); tests
compare it with :func:`step_exact`, and :func:`step_exact` with :func:`step_rk4` of ``ẋ = f(x) + g(x)u``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.plan_geometry import SMALL_TURN

__all__ = ["f", "g", "step_exact", "step_rk4"]

_SMALL_TURN = SMALL_TURN


def f(state: NDArray[np.float64]) -> NDArray[np.float64]:
    """Drift term of the unicycle: zero, a kinematic model [m/s, m/s, rad/s]."""
    return np.zeros(3)


def g(state: NDArray[np.float64]) -> NDArray[np.float64]:
    """Input matrix, shape (3, 2): columns for v [m/s] and ω [rad/s]."""
    c, s = math.cos(state[2]), math.sin(state[2])
    return np.array([[c, 0.0], [s, 0.0], [0.0, 1.0]])


def step_exact(state: NDArray[np.float64], u: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """Integrate the unicycle exactly over ``dt`` with ``u`` held constant (zero-order hold).

    The rear axle follows a circular arc of radius v/ω (a straight segment when ω = 0). The
    heading is not wrapped, so the state stays continuous; wrap it for display with
    :func:`wrap_angle`.

    Args:
        state: (x [m], y [m], θ [rad]).
        u: (v [m/s], ω [rad/s]).
        dt: Step length [s].

    Returns:
        The state after ``dt``.
    """
    x, y, th = float(state[0]), float(state[1]), float(state[2])
    v, w = float(u[0]), float(u[1])
    dth = w * dt
    th1 = th + dth
    if abs(dth) > _SMALL_TURN:
        x1 = x + v / w * (math.sin(th1) - math.sin(th))
        y1 = y - v / w * (math.cos(th1) - math.cos(th))
    else:
        # Second-order limit of the arc: chord along the mean heading.
        mid = th + 0.5 * dth
        x1 = x + v * dt * math.cos(mid)
        y1 = y + v * dt * math.sin(mid)
    return np.array([x1, y1, th1])


def step_rk4(state: NDArray[np.float64], u: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """One classical Runge-Kutta step of the unicycle (reference for :func:`step_exact`).

    Args:
        state: (x [m], y [m], θ [rad]).
        u: (v [m/s], ω [rad/s]).
        dt: Step length [s].

    Returns:
        The state after ``dt``.
    """
    u = np.asarray(u, dtype=np.float64)

    def rhs(s: NDArray[np.float64]) -> NDArray[np.float64]:
        return f(s) + g(s) @ u

    s0 = np.asarray(state, dtype=np.float64)
    k1 = rhs(s0)
    k2 = rhs(s0 + 0.5 * dt * k1)
    k3 = rhs(s0 + 0.5 * dt * k2)
    k4 = rhs(s0 + dt * k3)
    return s0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
