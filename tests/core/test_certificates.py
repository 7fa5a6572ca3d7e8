"""Lie derivatives and ∂h/∂t of every certificate (the numpy oracles, and the HOCBF) against finite differences."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles.certificates import QuadraticCLF, point_barriers, rear_axle_cbf, traditional_cbf, wall_cbf
from oracles.dynamics import step_exact

from cbf_gym.core.certificates import BarrierTerms, hocbf_fixed_speed
from cbf_gym.params import ControllerParams

EPS = 1e-6
coord = st.floats(-4, 4, allow_nan=False)
heading = st.floats(-3, 3, allow_nan=False)
control = st.tuples(st.floats(-2, 2), st.floats(-1.5, 1.5))


def _central_rate(fun, state, u, dt=EPS):
    """d/dt fun(x(t)) at t=0 along the unicycle flow with control u (central difference)."""
    return (fun(step_exact(state, u, dt)) - fun(step_exact(state, u, -dt))) / (2 * dt)


@settings(max_examples=100, deadline=None)
@given(x=coord, y=coord, th=heading, u=control)
def test_clf_lie_derivatives(x, y, th, u):
    clf = QuadraticCLF(ControllerParams().P)
    goal = np.array([5.0, 4.0, 0.2])
    s = np.array([x, y, th])
    u = np.array(u)
    V, LfV, LgV = clf.evaluate(s, goal)
    assert V > 0 and LfV == 0.0
    rate = _central_rate(lambda z: clf.value(z, goal), s, u)
    np.testing.assert_allclose(LfV + LgV @ u, rate, rtol=1e-5, atol=1e-6)


def test_clf_cross_terms_avoid_remark1_stall():
    """With θ = θ_g, the identity-P CLF has no ω lever (Remark 1); the cross terms provide one."""
    s, goal = np.array([0.0, 0.0, 0.0]), np.array([5.0, 4.0, 0.0])
    _, _, LgV_identity = QuadraticCLF(np.eye(3)).evaluate(s, goal)
    _, _, LgV_paper = QuadraticCLF(ControllerParams().P).evaluate(s, goal)
    assert LgV_identity[1] == 0.0
    assert abs(LgV_paper[1]) > 0.1


def _moving_h(fun, state, positions, velocities, dt):
    """h evaluated after the robot moves with u and the obstacles with their velocity for dt."""
    return fun(state, positions + velocities * dt)


@settings(max_examples=100, deadline=None)
@given(x=coord, y=coord, th=heading, u=control, ox=coord, oy=coord,
       vx=st.floats(-1, 1), vy=st.floats(-1, 1))
def test_rear_axle_and_traditional_cbf(x, y, th, u, ox, oy, vx, vy):
    s, u = np.array([x, y, th]), np.array(u)
    pos, vel, r = np.array([[ox, oy]]), np.array([[vx, vy]]), np.array([0.65])
    for lookahead, fun in ((0.15, lambda z, p: rear_axle_cbf(z, 0.15, p, vel, r).h[0]),
                           (0.0, lambda z, p: traditional_cbf(z, p, vel, r).h[0])):
        terms = rear_axle_cbf(s, 0.15, pos, vel, r) if lookahead else traditional_cbf(s, pos, vel, r)
        total = (fun(step_exact(s, u, EPS), pos + vel * EPS) - fun(step_exact(s, u, -EPS), pos - vel * EPS)) / (
            2 * EPS
        )
        predicted = terms.Lfh[0] + terms.Lgh[0] @ u + terms.dhdt[0]
        np.testing.assert_allclose(predicted, total, rtol=1e-5, atol=1e-5)
        # ∂h/∂t alone: robot frozen, obstacle moving.
        only_t = (fun(s, pos + vel * EPS) - fun(s, pos - vel * EPS)) / (2 * EPS)
        np.testing.assert_allclose(terms.dhdt[0], only_t, rtol=1e-5, atol=1e-6)
    trad = traditional_cbf(s, pos, vel, r)
    assert trad.Lgh[0, 1] == 0.0  # Remark 2: no ω term


def test_rear_axle_lgh_never_vanishes_outside_obstacle():
    rng = np.random.default_rng(0)
    for _ in range(500):
        s = rng.uniform(-3, 3, 3)
        pos = rng.uniform(-3, 3, (1, 2))
        t = rear_axle_cbf(s, 0.15, pos, np.zeros((1, 2)), np.array([0.5]))
        if t.h[0] >= 0:
            assert np.linalg.norm(t.Lgh[0]) > 0


@settings(max_examples=100, deadline=None)
@given(x=coord, y=coord, th=heading, w=st.floats(-1.5, 1.5), ox=coord, oy=coord,
       vx=st.floats(-1, 1), vy=st.floats(-1, 1))
def test_hocbf_psi_derivative(x, y, th, w, ox, oy, vx, vy):
    speed, a1 = 1.0, 1.5
    s = np.array([x, y, th])
    u = np.array([speed, w])
    pos, vel, r = np.array([[ox, oy]]), np.array([[vx, vy]]), np.array([0.65])
    terms = hocbf_fixed_speed(s, speed, a1, pos, vel, r)

    def psi(z, p):
        return hocbf_fixed_speed(z, speed, a1, p, vel, r).h[0]

    total = (psi(step_exact(s, u, EPS), pos + vel * EPS) - psi(step_exact(s, u, -EPS), pos - vel * EPS)) / (2 * EPS)
    np.testing.assert_allclose(terms.Lfh[0] + terms.Lgh[0] @ u + terms.dhdt[0], total, rtol=1e-5, atol=1e-5)
    assert terms.Lgh[0, 0] == 0.0
    # ψ₁ = ḣ + α₁ h with h the centre-point barrier.
    h = traditional_cbf(s, pos, vel, r).h[0]
    hdot = (traditional_cbf(step_exact(s, u, EPS), pos + vel * EPS, vel, r).h[0]
            - traditional_cbf(step_exact(s, u, -EPS), pos - vel * EPS, vel, r).h[0]) / (2 * EPS)
    np.testing.assert_allclose(terms.h[0], hdot + a1 * h, rtol=1e-5, atol=1e-5)


@settings(max_examples=50, deadline=None)
@given(x=coord, y=coord, th=heading, u=control)
def test_wall_cbf(x, y, th, u):
    s, u = np.array([x, y, th]), np.array(u)
    normals, offsets = np.array([[1.0, 0.0], [0.0, -1.0]]), np.array([5.0, 5.0])
    terms = wall_cbf(s, 0.15, normals, offsets, 0.25)
    c = s[:2] + 0.15 * np.array([np.cos(th), np.sin(th)])
    np.testing.assert_allclose(terms.h, offsets - normals @ c - 0.25)
    rate = _central_rate(lambda z: wall_cbf(z, 0.15, normals, offsets, 0.25).h, s, u)
    np.testing.assert_allclose(terms.Lgh @ u, rate, rtol=1e-5, atol=1e-6)


def test_barrier_terms_helpers():
    e = BarrierTerms.empty()
    assert len(e) == 0
    t = rear_axle_cbf(np.zeros(3), 0.15, np.array([[1.0, 0.0], [0.0, 2.0]]), np.zeros((2, 2)), np.ones(2) * 0.5)
    both = BarrierTerms.concatenate(t, e, t)
    assert len(both) == 4
    _, b = t.constraint(1.5)
    np.testing.assert_allclose(b, -(1.5 * t.h))


@settings(max_examples=100, deadline=None)
@given(x=coord, y=coord, th=heading, n=st.integers(0, 4), walls=st.booleans(), seed=st.integers(0, 2**16))
def test_point_barriers_equal_the_reference_functions(x, y, th, n, walls, seed):
    rng = np.random.default_rng(seed)
    s = np.array([x, y, th])
    pos, vel, r = rng.uniform(-4, 4, (n, 2)), rng.uniform(-1, 1, (n, 2)), rng.uniform(0.3, 0.9, n)
    normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    offsets = np.array([5.0, 5.0, 5.0, 5.0])
    for lookahead, ref in ((0.15, rear_axle_cbf(s, 0.15, pos, vel, r)), (0.0, traditional_cbf(s, pos, vel, r))):
        parts = [ref]
        if walls:
            parts.append(wall_cbf(s, lookahead, normals, offsets, 0.27))
            got = point_barriers(s, lookahead, pos, vel, r, normals, offsets, 0.27)
        else:
            got = point_barriers(s, lookahead, pos, vel, r)
        want = BarrierTerms.concatenate(*parts)
        for field in ("h", "Lfh", "Lgh", "dhdt"):
            np.testing.assert_allclose(getattr(got, field), getattr(want, field), rtol=1e-12, atol=1e-12)
