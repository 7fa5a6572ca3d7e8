"""The maximin fallback: finite, inside the box, walls hard, never worse than braking."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles.certificates import point_barriers
from oracles.fallback import maximin_action, worst_condition

from cbf_gym.core.certificates import BarrierTerms

U_MAX = np.array([2.0, 1.5])
NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
OFFSETS = np.array([4.0, 4.0, 4.0, 4.0])


def _split(terms, n):
    def part(sl):
        return BarrierTerms(terms.h[sl], terms.Lfh[sl], terms.Lgh[sl], terms.dhdt[sl])

    return part(slice(0, n)), part(slice(n, None))


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-3, 3), y=st.floats(-3, 3), th=st.floats(-3.1, 3.1), n=st.integers(1, 5),
       seed=st.integers(0, 2**16))
def test_maximin_is_finite_in_the_box_and_never_worse_than_braking(x, y, th, n, seed):
    rng = np.random.default_rng(seed)
    state = np.array([x, y, th])
    pos = state[:2] + rng.uniform(-1.2, 1.2, (n, 2))  # crowded: often infeasible
    vel = rng.uniform(-2, 2, (n, 2))
    terms = point_barriers(state, 0.15, pos, vel, rng.uniform(0.4, 0.9, n), NORMALS, OFFSETS, 0.25)
    obstacles, walls = _split(terms, n)
    fb = maximin_action(obstacles, walls, 1.5, -U_MAX, U_MAX)
    assert np.all(np.isfinite(fb.u)) and np.all(np.abs(fb.u) <= U_MAX + 1e-12)
    assert fb.kind in ("maximin", "brake")
    assert worst_condition(fb.u, obstacles, 1.5) >= worst_condition(np.zeros(2), obstacles, 1.5) - 1e-9
    if fb.kind == "maximin":
        # walls are hard constraints of the maximin problem
        a, b = walls.constraint(1.5)
        norm = np.hypot(a[:, 0], a[:, 1])
        assert np.all((a @ fb.u - b) / norm >= -1e-7)


def test_no_barriers_means_brake():
    fb = maximin_action(BarrierTerms.empty(), BarrierTerms.empty(), 1.5, -U_MAX, U_MAX)
    assert fb.kind == "brake" and np.all(fb.u == 0.0)
