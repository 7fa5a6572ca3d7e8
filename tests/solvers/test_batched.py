"""The batched exact solver agrees with daqp and the reference enumeration on random, degenerate and padded QPs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles.batched_qp import project, solve_filter_qp

from cbf_gym.core.certificates import BarrierTerms
from cbf_gym.core.qp import QPAssembler
from cbf_gym.params import Params
from cbf_gym.solvers.backends import DAQPSolver, ReferenceSolver

P = Params()
C = P.controller
HI = P.robot.u_max
LO = -HI
K = 8


def _random_batch(rng: np.random.Generator, n: int, clf: bool, degenerate: bool = False):
    """n QPs assembled by the single path, and the same rows padded into (n, K) arrays."""
    asm = QPAssembler(C.H if clf else None, C.Q, C.slack_weight, 16)
    A = np.zeros((n, K, 2))
    b = np.zeros((n, K))
    valid = np.zeros((n, K), dtype=bool)
    u_ref = rng.uniform(-1, 1, (n, 2)) * HI
    g = np.zeros((n, 2))
    c = np.zeros(n)
    problems = []
    for i in range(n):
        k = int(rng.integers(0, K + 1))
        Lgh = rng.normal(size=(k, 2))
        if degenerate and k >= 2:
            Lgh[1] = Lgh[0] * rng.choice([1.0, 2.0, -1.0])  # parallel or opposite rows
            if rng.random() < 0.5:
                Lgh[:, 1] = 0.0  # the traditional barrier: no ω column
        terms = BarrierTerms(rng.uniform(-0.5, 3, k), rng.normal(size=k), Lgh, rng.normal(size=k))
        clf_row = (float(rng.uniform(0, 20)), 0.0, rng.normal(size=2) * 3) if clf else None
        qp = asm.assemble(u_ref[i], clf_row, terms, C.alpha, LO, HI, gamma=C.gamma).copy()
        # shuffle the rows into random columns: padding between real rows
        cols = np.sort(rng.choice(K, size=k, replace=False))
        A[i, cols] = qp.A[1:1 + k, :2]
        used = np.isfinite(qp.l[1:1 + k])
        b[i, cols] = np.where(used, qp.l[1:1 + k], 0.0)
        valid[i, cols] = used
        if clf:
            g[i], c[i] = qp.A[0, :2], qp.u[0]
        problems.append(qp)
    return problems, u_ref, A, b, valid, (g, c) if clf else None


@pytest.mark.parametrize("clf", [False, True])
@pytest.mark.parametrize("degenerate", [False, True])
def test_agrees_with_daqp_and_reference(clf: bool, degenerate: bool) -> None:
    rng = np.random.default_rng(int(clf) + 2 * int(degenerate))
    problems, u_ref, A, b, valid, clf_rows = _random_batch(rng, 300, clf, degenerate)
    res = solve_filter_qp(u_ref, A, b, valid, C.Q, LO, HI, H=C.H if clf else None, clf=clf_rows,
                          slack_weight=C.slack_weight)
    daqp, ref = DAQPSolver(), ReferenceSolver()
    n_ok = 0
    for i, qp in enumerate(problems):
        d = daqp.solve(qp)
        assert bool(res.ok[i]) == d.ok, i
        assert res.status[i] == ("solved" if d.ok else "infeasible")
        if d.ok:
            n_ok += 1
            np.testing.assert_allclose(res.u[i], d.u, atol=1e-9, rtol=0)
            assert res.delta[i] == pytest.approx(d.delta, abs=1e-9)
            if qp.n_barriers <= 5:
                r = ref.solve(qp)
                np.testing.assert_allclose(res.u[i], r.u, atol=1e-9, rtol=0)
        else:
            assert np.isnan(res.u[i]).all() and np.isnan(res.delta[i])
    assert 50 < n_ok < 300  # both feasible and infeasible QPs were compared


def test_empty_batch_and_no_rows() -> None:
    res = solve_filter_qp(np.zeros((0, 2)), np.zeros((0, 3, 2)), np.zeros((0, 3)), np.zeros((0, 3), bool), C.Q, LO, HI)
    assert res.u.shape == (0, 2)
    u_ref = np.array([[1.0, -0.5], [3.0, 0.0]])  # the second outside the box: clipped by the projection
    res = solve_filter_qp(u_ref, np.zeros((2, 0, 2)), np.zeros((2, 0)), np.zeros((2, 0), bool), C.Q, LO, HI)
    np.testing.assert_allclose(res.u, [[1.0, -0.5], [2.0, 0.0]])
    assert res.ok.all()


def test_constant_rows_and_padding() -> None:
    # a zero-normal row 0 ≥ b is infeasible for b > 0, says nothing for b ≤ 0; padding never counts
    w0 = np.array([[5.0, 0.0], [5.0, 0.0], [5.0, 0.0]])
    A = np.array([[[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [-1.0, 0.0]], [[0.0, 0.0], [-1.0, 0.0]]])
    b = np.array([[1.0, 0.0], [-1.0, -1.0], [1.0, 7.0]])
    valid = np.array([[True, True], [True, True], [True, False]])
    w, ok, _ = project(w0, A, b, valid)
    assert ok.tolist() == [False, True, False]
    np.testing.assert_allclose(w[1], [1.0, 0.0])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), d=st.sampled_from([2, 3]))
def test_projection_is_the_kkt_point(seed: int, d: int) -> None:
    """Against brute force: the answer is feasible and no feasible sample is closer."""
    rng = np.random.default_rng(seed)
    n, k = 8, 6
    A = rng.normal(size=(n, k, d))
    b = rng.normal(size=(n, k)) - 1.0
    valid = rng.random((n, k)) < 0.8
    w0 = rng.normal(size=(n, d)) * 3
    w, ok, _ = project(w0, A, b, valid)
    samples = rng.normal(size=(4000, d)) * 4
    for i in range(n):
        feas = ((samples @ A[i].T - b[i]) >= 0) | ~valid[i]
        inside = samples[feas.all(axis=1)]
        if ok[i]:
            norm = np.linalg.norm(A[i], axis=1)
            assert (((A[i] @ w[i] - b[i]) / norm)[valid[i]] >= -1e-9).all()
            if inside.size:
                assert np.linalg.norm(inside - w0[i], axis=1).min() >= np.linalg.norm(w[i] - w0[i]) - 1e-9
        else:
            assert inside.size == 0
