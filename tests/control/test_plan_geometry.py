"""The one compiled arc (``plan_geometry.arc``: the env's step and every plan's) against the numpy oracle."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles.dynamics import step_exact

from cbf_gym.control.plan_geometry import SMALL_TURN, arc, body_centres


@settings(max_examples=300, deadline=None)
@given(x=st.floats(-5, 5), y=st.floats(-5, 5), th=st.floats(-6.3, 6.3), v=st.floats(-2, 2),
       w=st.one_of(st.floats(-1.5, 1.5), st.sampled_from([0.0, 1e-12, -3e-9, 2e-8])), dt=st.sampled_from([0.1, 0.05]))
def test_arc_equals_the_exact_step(x, y, th, v, w, dt):
    got = np.array(arc(x, y, th, v, w, dt))
    np.testing.assert_allclose(got, step_exact(np.array([x, y, th]), np.array([v, w]), dt), rtol=0, atol=1e-12)


def test_body_centres_follow_the_arc_from_the_origin():
    rng = np.random.default_rng(0)
    inputs = np.stack((rng.uniform(-2, 2, (4, 12)), rng.uniform(-1.5, 1.5, (4, 12))), axis=-1)
    inputs[0, :, 1] = 0.1 * SMALL_TURN  # straight: the chord limit
    q, _ = body_centres(inputs, 0.1, 0.15)
    for i in range(inputs.shape[0]):
        s = np.zeros(3)
        for k in range(inputs.shape[1]):
            s = step_exact(s, inputs[i, k], 0.1)
            centre = s[:2] + 0.15 * np.array([np.cos(s[2]), np.sin(s[2])])
            np.testing.assert_allclose([q[i, k + 1].real, q[i, k + 1].imag], centre, rtol=0, atol=1e-12)
