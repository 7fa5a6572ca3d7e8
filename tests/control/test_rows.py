"""The compiled rows (``cbf_gym.control.rows``) against the numpy oracles, family by family, and the QP they make."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles.certificates import QuadraticCLF, point_barriers, tightening

from cbf_gym import CLFCBFQP, Walls
from cbf_gym.core.qp import QPAssembler
from cbf_gym.params import Params

coord = st.floats(-4, 4, allow_nan=False)
heading = st.floats(-3.1, 3.1, allow_nan=False)
WALLS = Walls.box(-5.0, 5.0, -5.0, 5.0)


@settings(max_examples=150, deadline=None)
@given(x=coord, y=coord, th=heading, n=st.integers(0, 5), walls=st.booleans(), seed=st.integers(0, 2**16),
       barrier=st.sampled_from(["rear_axle", "traditional"]), sampled=st.booleans(),
       margin=st.sampled_from([0.0, 0.05]))
def test_kernel_rows_equal_the_oracle(x, y, th, n, walls, seed, barrier, sampled, margin):
    params = Params()
    rng = np.random.default_rng(seed)
    s = np.array([x, y, th])
    pos, vel, r = rng.uniform(-4, 4, (n, 2)), rng.uniform(-1, 1, (n, 2)), rng.uniform(0.2, 0.9, n)
    ctrl = CLFCBFQP(params, barrier=barrier, clf=False, margin=margin, sampled_data=sampled)
    got = ctrl.barriers(s, pos, vel, r, WALLS if walls else None)
    lk = params.robot.lookahead if barrier == "rear_axle" else 0.0
    safe = r + params.robot.radius + margin
    if walls:
        want = point_barriers(s, lk, pos, vel, safe, WALLS.normals, WALLS.offsets, params.robot.radius + margin)
    else:
        want = point_barriers(s, lk, pos, vel, safe)
    lfh = want.Lfh - (tightening(params, lk, want.h, vel, safe) if sampled else 0.0)
    np.testing.assert_allclose(got.h, want.h, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got.Lfh, lfh, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got.Lgh, want.Lgh, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got.dhdt, want.dhdt, rtol=1e-12, atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(x=coord, y=coord, th=heading, gx=coord, gy=coord, gth=heading)
def test_kernel_clf_terms_equal_the_oracle(x, y, th, gx, gy, gth):
    params = Params()
    s, goal = np.array([x, y, th]), np.array([gx, gy, gth])
    V, LfV, LgV = CLFCBFQP(params).clf_terms(s, goal)
    V0, LfV0, LgV0 = QuadraticCLF(params.controller.P).evaluate(s, goal)
    assert LfV == LfV0 == 0.0
    np.testing.assert_allclose(V, V0, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(LgV, LgV0, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("sampled", [False, True])
def test_qp_from_kernel_rows_equals_the_qp_from_raw_terms(sampled):
    """The rows daqp and OSQP get (normalised in the kernel) are those the assembler makes from the raw terms."""
    params = Params()
    rng = np.random.default_rng(7)
    ctrl = CLFCBFQP(params, sampled_data=sampled, max_barriers=12)
    asm = QPAssembler(params.controller.H, params.controller.Q, params.controller.slack_weight, 12)
    for _ in range(50):
        s = np.array([*rng.uniform(-3, 3, 2), rng.uniform(-3, 3)])
        pos, vel, r = rng.uniform(-4, 4, (6, 2)), rng.uniform(-1, 1, (6, 2)), rng.uniform(0.2, 0.9, 6)
        u_ref = rng.uniform(-1, 1, 2)
        ctrl.solve(s, (5.0, 4.0, 0.0), pos, vel, r, u_ref, WALLS)
        got = ctrl.last_problem.copy()
        lo, hi = -np.array([params.robot.v_max, params.robot.omega_max]), np.array([params.robot.v_max,
                                                                                    params.robot.omega_max])
        want = asm.assemble(u_ref, ctrl.clf_terms(s, (5.0, 4.0, 0.0)), ctrl.barriers(s, pos, vel, r, WALLS),
                            params.controller.alpha, lo, hi, gamma=params.controller.gamma)
        for field in ("P", "q", "A", "l", "u", "barrier_values"):
            np.testing.assert_allclose(getattr(got, field), getattr(want, field), rtol=1e-12, atol=1e-12)


def test_rows_refuse_mismatched_obstacle_arrays():
    with pytest.raises(ValueError, match="radii"):
        CLFCBFQP().barriers(np.zeros(3), np.zeros((2, 2)), np.zeros((2, 2)), np.ones(3))
    with pytest.raises(ValueError, match="velocities"):
        CLFCBFQP().solve(np.zeros(3), np.zeros(3), np.zeros((2, 2)), np.zeros((1, 2)), np.ones(2), np.zeros(2))
