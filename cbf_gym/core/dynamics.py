"""Unicycle geometry of one pose (numpy): the heading wrap and the robot disc's centre (the paper's eq. 2).

State ``x = (x_p [m], y_p [m], θ [rad])`` of the rear axle, control ``u = (v [m/s], ω [rad/s])``:
``ẋ = f(x) + g(x)u`` with ``f = 0`` and ``g = [[cos θ, 0], [sin θ, 0], [0, 1]]`` (eq. 1). Its exact step, the arc
of a held input, is compiled once for the env and the horizon layer alike
(:func:`cbf_gym.control.plan_geometry.arc`); the numpy forms of the model and its step are the tests' oracle
(``tests/oracles/dynamics.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

__all__ = ["robot_centre", "wrap_angle"]


def wrap_angle(angle: float) -> float:
    """Wrap an angle to [-π, π) [rad]."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def robot_centre(state: NDArray[np.float64], lookahead: float) -> NDArray[np.float64]:
    """Centre of the robot disc, ``lookahead`` [m] ahead of the rear axle (eq. 2) [m]."""
    th = state[2]
    return np.array([state[0] + lookahead * math.cos(th), state[1] + lookahead * math.sin(th)])
