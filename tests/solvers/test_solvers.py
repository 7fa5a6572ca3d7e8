"""Solver back ends: exactness against the reference, KKT conditions, failures never leak."""

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbf_gym.control.controllers import CLFCBFQP
from cbf_gym.core.certificates import Walls
from cbf_gym.params import Params, SolverParams
from cbf_gym.solvers.backends import DAQPSolver, OSQPSolver, ReferenceSolver, SolveStatus, make_solver

BACKENDS = ["daqp", "osqp"]


def _controller(backend, barrier="rear_axle", clf=True, max_barriers=6):
    return CLFCBFQP(Params(solver=SolverParams(backend=backend)), barrier=barrier, clf=clf,
                    max_barriers=max_barriers)


def _kkt_ok(problem, z, tol=1e-6):
    """Stationarity with sign-correct multipliers on the rows active at z."""
    Az = problem.A @ z
    low = np.isfinite(problem.l) & (np.abs(Az - problem.l) <= 1e-7)
    up = np.isfinite(problem.u) & (np.abs(Az - problem.u) <= 1e-7)
    grad = problem.P @ z + problem.q
    idx = np.flatnonzero(low | up)
    if idx.size == 0:
        return np.linalg.norm(grad) <= tol
    M = problem.A[idx]
    lam, *_ = np.linalg.lstsq(M.T, -grad, rcond=None)
    stationary = np.linalg.norm(M.T @ lam + grad) <= tol * max(1.0, np.linalg.norm(grad))
    sign = np.where(low[idx] & ~up[idx], -1.0, np.where(up[idx] & ~low[idx], 1.0, 0.0))
    return stationary and np.all(lam * sign >= -tol)


scene = st.fixed_dictionaries({
    "state": st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-3.1, 3.1)),
    "obstacles": st.lists(
        st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-1, 1), st.floats(-1, 1), st.floats(0.1, 0.6)),
        min_size=0, max_size=4,
    ),
    "u_ref": st.tuples(st.floats(-2, 2), st.floats(-1.5, 1.5)),
    "barrier": st.sampled_from(["rear_axle", "traditional", "hocbf"]),
    "clf": st.booleans(),
    "walls": st.booleans(),
})


@pytest.mark.parametrize("backend", BACKENDS)
@settings(max_examples=150, deadline=None)
@given(case=scene)
def test_backends_match_exact_reference(backend, case):
    ctrl = _controller(backend, case["barrier"], case["clf"], max_barriers=8)
    obs = np.array(case["obstacles"]).reshape(-1, 5)
    walls = Walls.box(-4, 4, -4, 4) if case["walls"] else None
    res = ctrl.solve(case["state"], (5.0, 4.0, 0.0), obs[:, :2], obs[:, 2:4], obs[:, 4], case["u_ref"], walls)
    ref = ReferenceSolver().solve(ctrl.last_problem)
    if ref.ok and backend == "osqp" and not res.ok:
        # ADMM can stall on near-degenerate QPs (CLF and CBF rows nearly parallel): that must be
        # reported as a failure (out of iterations, or inaccurate: two nearly coincident obstacles), never returned
        # as an answer. daqp (the default) never fails here.
        assert res.status in (SolveStatus.MAX_ITER, SolveStatus.INACCURATE) and np.all(np.isnan(res.u))
        return
    if ref.ok:
        assert res.ok, res.status
        np.testing.assert_allclose(res.u, ref.u, atol=1e-5)
        assert abs(res.delta - ref.delta) <= 1e-5 * max(1.0, abs(ref.delta))
        assert res.violation <= 1e-6
        z = np.array([*res.u, res.delta])
        assert _kkt_ok(ctrl.last_problem, z, tol=1e-5)
        assert np.all(np.abs(res.u) <= np.array([2.0, 1.5]) + 1e-9)
    else:
        assert not res.ok and res.status in (SolveStatus.INFEASIBLE, SolveStatus.FAILED, SolveStatus.INACCURATE)
        assert np.all(np.isnan(res.u))


def _infeasible(ctrl):
    # Robot inside an obstacle that charges at it faster than it can flee.
    return ctrl.solve(np.zeros(3), (5, 4, 0), np.array([[0.3, 0.0]]), np.array([[-10.0, 0.0]]), np.array([0.5]),
                      np.zeros(2))


@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_qp_never_leaks_garbage(backend):
    ctrl = _controller(backend, clf=False)
    res = _infeasible(ctrl)
    assert ReferenceSolver().solve(ctrl.last_problem).status is SolveStatus.INFEASIBLE
    assert res.status is SolveStatus.INFEASIBLE and not res.ok
    assert np.all(np.isnan(res.u)) and np.isnan(res.delta)
    # The next feasible solve is clean again (OSQP's warm start was dropped).
    ok = ctrl.solve(np.zeros(3), (5, 4, 0), np.array([[3.0, 0.0]]), np.zeros((1, 2)), np.array([0.5]), np.zeros(2))
    assert ok.ok and np.all(np.abs(ok.u) <= 2.0)


def test_osqp_max_iterations_is_a_failure():
    ctrl = CLFCBFQP(Params(solver=SolverParams(backend="osqp", max_iter=1, polishing=False)), max_barriers=4)
    res = ctrl.solve(np.zeros(3), (5, 4, 0), np.array([[0.9, 0.1]]), np.zeros((1, 2)), np.array([0.4]), np.zeros(2))
    assert res.status is SolveStatus.MAX_ITER and not res.ok and np.all(np.isnan(res.u))


def test_osqp_fixed_pattern_survives_obstacles_appearing_moving_vanishing():
    ctrl = _controller("osqp", clf=True, max_barriers=5)
    solver = ctrl.solver
    rng = np.random.default_rng(3)
    state = np.array([0.0, 0.0, 0.2])
    handle = None
    for n in [0, 1, 3, 5, 2, 0, 4, 5, 1]:
        pos = rng.uniform(-1.5, 1.5, (n, 2)) + np.array([1.5, 0.0])
        res = ctrl.solve(state, (5, 4, 0), pos, rng.uniform(-0.5, 0.5, (n, 2)), np.full(n, 0.2), np.zeros(2))
        ref = ReferenceSolver().solve(ctrl.last_problem)
        assert res.ok == ref.ok
        if ref.ok:
            np.testing.assert_allclose(res.u, ref.u, atol=1e-5)
        if handle is None:
            handle = solver._solver
        if res.ok:
            assert solver._solver is handle  # updated in place, never set up again


def test_active_rows_and_result_fields():
    ctrl = _controller("daqp", clf=False, max_barriers=3)
    # Propose driving straight into an obstacle: the filter must cut v and the row becomes active.
    res = ctrl.solve(np.zeros(3), (5, 4, 0), np.array([[0.9, 0.0], [10.0, 10.0]]), np.zeros((2, 2)),
                     np.array([0.4, 0.4]), np.array([2.0, 0.0]))
    assert res.ok and res.active == (0,)
    assert res.u[0] < 2.0
    assert res.h.shape == (2,) and res.iterations >= 0 and res.solve_time > 0
    assert res.delta == pytest.approx(0.0, abs=1e-9)


def test_osqp_solver_pickles_and_rebuilds():
    ctrl = _controller("osqp")
    args = (np.zeros(3), (5, 4, 0), np.array([[1.0, 0.1]]), np.zeros((1, 2)), np.array([0.4]), np.zeros(2))
    first = ctrl.solve(*args)
    clone = pickle.loads(pickle.dumps(ctrl))
    again = clone.solve(*args)
    np.testing.assert_allclose(first.u, again.u, atol=1e-9)


def test_make_solver():
    assert isinstance(make_solver(SolverParams(backend="daqp")), DAQPSolver)
    assert isinstance(make_solver(SolverParams(backend="osqp")), OSQPSolver)


@settings(max_examples=150, deadline=None)
@given(case=scene)
def test_filter_shortcut_equals_the_full_qp(case):
    """A proposal that already satisfies every row is returned without a solve; else the QP runs."""
    if case["barrier"] == "hocbf":
        return
    obs = np.array(case["obstacles"]).reshape(-1, 5)
    walls = Walls.box(-4, 4, -4, 4) if case["walls"] else None
    args = (case["state"], (5.0, 4.0, 0.0), obs[:, :2], obs[:, 2:4], obs[:, 4], case["u_ref"], walls)
    fast = CLFCBFQP(barrier=case["barrier"], clf=False, max_barriers=8, shortcut=True).solve(*args)
    full_ctrl = CLFCBFQP(barrier=case["barrier"], clf=False, max_barriers=8)
    full = full_ctrl.solve(*args)
    assert fast.ok == full.ok
    if full.ok:
        np.testing.assert_allclose(fast.u, full.u, atol=1e-6)
        if fast.iterations == 0 and fast.u.tolist() == list(case["u_ref"]):
            assert full_ctrl.last_problem.violation(np.array([*case["u_ref"], 0.0])) <= 1e-9
