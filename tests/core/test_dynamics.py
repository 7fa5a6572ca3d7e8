"""Unicycle kinematics: exact arc step against RK4 with tiny steps, and the robot centre."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles.dynamics import f, g, step_exact, step_rk4

from cbf_gym.core.dynamics import robot_centre, wrap_angle

finite = st.floats(-5, 5, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(x=finite, y=finite, th=st.floats(-7, 7), v=st.floats(-2, 2), w=st.floats(-1.5, 1.5))
def test_exact_step_matches_fine_rk4(x, y, th, v, w):
    s0 = np.array([x, y, th])
    u = np.array([v, w])
    exact = step_exact(s0, u, 0.1)
    fine = s0
    for _ in range(50):
        fine = step_rk4(fine, u, 0.002)
    # the arc formula v/ω·(sin θ1 − sin θ) cancels for tiny turns: its rounding grows as |v/ω|·eps (~1e-9 at
    # ω·dt ≈ 1e-8, just above the straight-line switch); the tolerance says so (below the switch the straight-line
    # limit is used and no such term applies: a subnormal ω must not make the tolerance infinite)
    arc = abs(w * 0.1) > 1e-9
    tol = 1e-10 + 8 * np.finfo(float).eps * (abs(v / w) if arc else 0.0)
    assert np.isfinite(tol)
    np.testing.assert_allclose(exact, fine, atol=tol)


def test_straight_and_zero_turn_limit():
    s = step_exact(np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0]), 0.5)
    np.testing.assert_allclose(s, [0.5, 0.0, 0.0])
    a = step_exact(np.array([1.0, 2.0, 0.3]), np.array([1.0, 1e-12]), 0.1)
    b = step_exact(np.array([1.0, 2.0, 0.3]), np.array([1.0, 1e-6]), 0.1)
    np.testing.assert_allclose(a, b, atol=1e-7)


def test_full_circle_returns_home():
    s = np.array([0.3, -0.2, 0.1])
    w = 1.0
    T = 2 * math.pi / w
    end = step_exact(s, np.array([1.0, w]), T)
    np.testing.assert_allclose(end[:2], s[:2], atol=1e-12)


def test_vector_fields_and_centre():
    s = np.array([1.0, 2.0, math.pi / 2])
    assert np.all(f(s) == 0)
    np.testing.assert_allclose(g(s), [[0, 0], [1, 0], [0, 1]], atol=1e-15)
    np.testing.assert_allclose(robot_centre(s, 0.15), [1.0, 2.15])


def test_wrap_angle():
    assert wrap_angle(math.pi) == -math.pi
    assert abs(wrap_angle(2 * math.pi + 0.1) - 0.1) < 1e-12
    assert abs(wrap_angle(-0.1) + 0.1) < 1e-15
