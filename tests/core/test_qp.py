"""QP assembly: the layout, the fixed sparsity pattern and the row transformations."""

import numpy as np
import pytest
from oracles.certificates import rear_axle_cbf, traditional_cbf

from cbf_gym.control.controllers import CLFCBFQP
from cbf_gym.core.certificates import BarrierTerms, Walls
from cbf_gym.core.qp import QPAssembler, QPLayout
from cbf_gym.params import ControllerParams


def test_layout_pattern():
    lay = QPLayout(4)
    assert lay.n_rows == 7
    mask = lay.pattern()
    assert mask[0].all()  # CLF row: v, ω, δ
    assert mask[1:5, :2].all() and not mask[1:5, 2].any()  # barriers: v, ω only
    assert mask[5].tolist() == [True, False, False] and mask[6].tolist() == [False, True, False]
    rows, cols = lay.csc_index()
    assert np.all(np.diff(cols) >= 0)  # column-major order
    assert len(rows) == mask.sum()


def test_objective_matches_the_papers_cost():
    c = ControllerParams()
    asm = QPAssembler(c.H, c.Q, c.slack_weight, max_barriers=2)
    u_ref = np.array([0.7, -0.3])
    qp = asm.assemble(u_ref, (1.0, 0.0, np.array([0.5, 0.1])), BarrierTerms.empty(), 1.5,
                      -np.ones(2), np.ones(2), gamma=0.5)
    rng = np.random.default_rng(1)
    for _ in range(20):
        z = rng.normal(size=3)
        u, d = z[:2], z[2]
        paper = 0.5 * u @ c.H @ u + c.slack_weight * d**2 + (u - u_ref) @ c.Q @ (u - u_ref)
        assert qp.objective(z) + u_ref @ c.Q @ u_ref == pytest.approx(paper, rel=1e-12, abs=1e-12)
    # CLF row: L_gV u - δ ≤ -L_fV - γV
    assert qp.A[0].tolist() == [0.5, 0.1, -1.0] and qp.u[0] == -0.5 and qp.l[0] == -np.inf


def test_barrier_rows_are_normalised_equivalents():
    asm = QPAssembler(None, np.eye(2), 1000.0, max_barriers=3)
    s = np.array([0.0, 0.0, 0.3])
    terms = rear_axle_cbf(s, 0.15, np.array([[0.9, 0.2], [1.2, -0.4]]), np.array([[-0.5, 0.0], [0, 0]]),
                          np.array([0.65, 0.65]))
    qp = asm.assemble(np.zeros(2), None, terms, 1.5, -np.array([2, 1.5]), np.array([2, 1.5]))
    a, b = terms.constraint(1.5)
    rng = np.random.default_rng(2)
    for _ in range(200):
        u = rng.uniform(-2, 2, 2)
        original = a @ u >= b
        scaled = qp.A[1:3, :2] @ u >= qp.l[1:3]
        assert np.array_equal(original, scaled)
    np.testing.assert_allclose(np.linalg.norm(qp.A[1:3, :2], axis=1), 1.0)
    assert qp.l[3] == -np.inf and qp.u[3] == np.inf  # unused row


def test_far_obstacle_rows_are_dropped_but_pattern_kept():
    asm = QPAssembler(None, np.eye(2), 1000.0, max_barriers=2)
    s = np.zeros(3)
    terms = rear_axle_cbf(s, 0.15, np.array([[50.0, 0.0], [0.8, 0.0]]), np.zeros((2, 2)), np.array([0.65, 0.65]))
    qp = asm.assemble(np.zeros(2), None, terms, 1.5, -np.array([2, 1.5]), np.array([2, 1.5]))
    assert qp.l[1] == -np.inf  # the whole box satisfies it
    assert np.isfinite(qp.l[2])  # the near one stays
    assert qp.A[1, 0] != 0  # data kept, only the bound is relaxed
    np.testing.assert_allclose(qp.barrier_values, terms.h)


def test_traditional_row_keeps_a_structural_zero():
    asm = QPAssembler(None, np.eye(2), 1000.0, max_barriers=1)
    terms = traditional_cbf(np.zeros(3), np.array([[0.9, 0.0]]), np.zeros((1, 2)), np.array([0.65]))
    qp = asm.assemble(np.zeros(2), None, terms, 1.5, -np.ones(2), np.ones(2))
    rows, cols = qp.layout.csc_index()
    data = qp.A[rows, cols]
    assert data.shape == (len(rows),)  # a fixed-length data vector, explicit zero included
    assert qp.A[1, 1] == 0.0


def test_too_many_barriers_is_an_error():
    ctrl = CLFCBFQP(max_barriers=2)
    with pytest.raises(ValueError, match="max_barriers"):
        ctrl.solve(np.zeros(3), np.ones(3), np.ones((3, 2)) * 5, np.zeros((3, 2)), np.ones(3) * 0.1, np.zeros(2))
    with pytest.raises(ValueError, match="max_barriers"):
        ctrl.solve(np.zeros(3), np.ones(3), np.ones((1, 2)) * 5, np.zeros((1, 2)), np.ones(1) * 0.1, np.zeros(2),
                   walls=Walls.box(-10, 10, -10, 10))


def test_controller_rejects_bad_config():
    with pytest.raises(ValueError, match="barrier"):
        CLFCBFQP(barrier="magic")
    with pytest.raises(ValueError, match="margin"):
        CLFCBFQP(margin=-0.1)
    with pytest.raises(ValueError, match="x_min"):
        Walls.box(1, 0, 0, 1)
