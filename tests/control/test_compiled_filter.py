"""The compiled (numba) one-step filter gives the numpy kernel's answers on random SafetyBatches."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from oracles.batched_filter import BRAKE, MAXIMIN, BatchedCBFQP

from cbf_gym import SafetyBatch
from cbf_gym.params import Params

_WALL_NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def _batch(rng: np.random.Generator, n: int, m: int, w: int, *, junk_padding: bool = False) -> SafetyBatch:
    """N random worlds: obstacles crowding the robot (some overlapping it), walls of a box, random padding.

    Degenerate rows on purpose: duplicated obstacles (parallel rows), obstacles centred on the controlled
    point (zero gradient: constant rows), robots outside the walls.
    """
    robot = np.column_stack((rng.uniform(-2.5, 2.5, (n, 2)), rng.uniform(-np.pi, np.pi, n)))
    spread = rng.choice([0.4, 1.0, 3.0], size=(n, 1, 1))
    pos = robot[:, None, :2] + rng.normal(0.0, 1.0, (n, m, 2)) * spread
    vel = rng.uniform(-1.0, 1.0, (n, m, 2)) * rng.choice([0.0, 1.0], size=(n, m, 1), p=[0.3, 0.7])
    rad = rng.uniform(0.1, 0.6, (n, m))
    omask = rng.random((n, m)) < rng.uniform(0.2, 1.0, (n, 1))
    if m >= 2:  # a duplicated obstacle and one on the controlled point (l = 0.15 ahead of the axle)
        dup = rng.random(n) < 0.2
        pos[dup, 1], vel[dup, 1], rad[dup, 1], omask[dup, 1] = pos[dup, 0], vel[dup, 0], rad[dup, 0], omask[dup, 0]
        on = rng.random(n) < 0.05
        pos[on, 0] = robot[on, :2] + 0.15 * np.column_stack((np.cos(robot[on, 2]), np.sin(robot[on, 2])))
        vel[on, 0] = 0.0
    normals = np.tile(_WALL_NORMALS[:w], (n, 1, 1)) if w <= 4 else rng.normal(size=(n, w, 2))
    normals /= np.linalg.norm(normals, axis=2, keepdims=True)
    offsets = rng.uniform(2.0, 3.5, (n, w))
    wmask = rng.random((n, w)) < 0.8
    if not junk_padding:  # padding is zeros, as SafetyBatch.stack and the native env write it
        pos[~omask], vel[~omask], rad[~omask] = 0.0, 0.0, 0.0
        normals[~wmask], offsets[~wmask] = 0.0, 0.0
    return SafetyBatch(time=np.zeros(n), robot=robot, goal=np.zeros((n, 3)), robot_radius=0.25, lookahead=0.15,
                       obstacle_positions=pos, obstacle_velocities=vel, obstacle_radii=rad, obstacle_mask=omask,
                       previous_action=np.zeros((n, 2)), wall_normals=normals, wall_offsets=offsets,
                       wall_mask=wmask, v_max=2.0, omega_max=1.5, dt=0.1)


def _proposals(rng: np.random.Generator, n: int, u_max: np.ndarray) -> np.ndarray:
    u = rng.uniform(-1.0, 1.0, (n, 2))
    corner = rng.random(n) < 0.2
    u[corner] = np.sign(u[corner])  # on the box's corners
    u[rng.random(n) < 0.1] = 0.0
    return u * u_max


def _assert_same(fast: Any, ref: Any) -> None:
    np.testing.assert_array_equal(fast.ok, ref.ok)
    np.testing.assert_array_equal(fast.shortcut, ref.shortcut)
    np.testing.assert_array_equal(fast.fallback, ref.fallback)
    np.testing.assert_allclose(fast.u, ref.u, atol=1e-9, rtol=0)  # NaN where both leave it (on_infeasible="none")
    np.testing.assert_allclose(fast.delta, ref.delta, atol=0, rtol=0)
    np.testing.assert_allclose(fast.min_h, ref.min_h, atol=1e-12, rtol=0)
    np.testing.assert_array_equal(fast.active, ref.active)


@pytest.mark.parametrize(("m", "w"), [(8, 4), (3, 0), (0, 4), (0, 0), (12, 6), (1, 1)])
@pytest.mark.parametrize("kwargs", [{}, {"barrier": "traditional", "margin": 0.05}, {"sampled_data": False},
                                    {"on_infeasible": "brake"}, {"on_infeasible": "none"}])
@pytest.mark.parametrize("compiled_fallback", [False, True])
def test_compiled_equals_numpy(m: int, w: int, kwargs: dict[str, Any], compiled_fallback: bool) -> None:
    fast = BatchedCBFQP(backend="compiled", compiled_fallback=compiled_fallback, **kwargs)
    ref = BatchedCBFQP(backend="numpy", **kwargs)
    rng = np.random.default_rng([m, w, len(kwargs)])
    seen = {"shortcut": 0, "qp": 0, "infeasible": 0}
    for trial in range(6):
        batch = _batch(rng, 200, m, w, junk_padding=trial % 2 == 1)
        u_ref = _proposals(rng, 200, fast.u_max)
        a, b = fast.solve(batch, u_ref), ref.solve(batch, u_ref)
        _assert_same(a, b)
        seen["shortcut"] += int(b.shortcut.sum())
        seen["qp"] += int((b.ok & ~b.shortcut).sum())
        seen["infeasible"] += int((~b.ok).sum())
        mode = kwargs.get("on_infeasible", "fallback")
        if mode == "fallback":
            assert np.isfinite(a.u).all() and np.isin(a.fallback[~a.ok], (MAXIMIN, BRAKE)).all()
        elif mode == "brake":
            assert (a.fallback[~a.ok] == BRAKE).all() and (a.u[~a.ok] == 0.0).all()
        else:
            assert np.isnan(a.u[~a.ok]).all()
    assert seen["shortcut"] > 0
    if m + w:
        assert seen["qp"] > 0
    if m >= 8:
        assert seen["infeasible"] > 0


def test_compiled_equals_numpy_on_the_env_states() -> None:
    """The native env's own batches (every level, random proposals) give the same answers."""
    import gymnasium as gym

    import cbf_gym  # noqa: F401

    fast, ref = BatchedCBFQP(backend="compiled", compiled_fallback=True), BatchedCBFQP(backend="numpy")
    for level in (0, 1, 2):
        env = gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=32, vectorization_mode="vector_entry_point", level=level)
        env.reset(seed=level)
        rng = np.random.default_rng(level)
        for _ in range(40):
            batch = env.unwrapped.safety_batch()
            a = rng.uniform(-1.0, 1.0, (32, 2))
            _assert_same(fast.solve(batch, a * fast.u_max), ref.solve(batch, a * ref.u_max))
            env.step(a.astype(np.float32))
        env.close()


def test_backend_choice_and_validation() -> None:
    assert BatchedCBFQP().backend == "compiled"
    assert BatchedCBFQP(clf=True).backend == "numpy"
    assert BatchedCBFQP(backend="numpy").backend == "numpy"
    with pytest.raises(ValueError, match="backend"):
        BatchedCBFQP(backend="cuda")
    with pytest.raises(ValueError, match="pure filter"):
        BatchedCBFQP(clf=True, backend="compiled")


def test_filter_consts_name_their_fields() -> None:
    from cbf_gym.control.kernel_consts import FILTER_CONSTS, filter_consts

    p = Params()
    k = filter_consts(p, p.robot.lookahead, margin=0.05)
    assert k.dtype == FILTER_CONSTS and k.shape == (1,) and not k.flags.writeable
    assert k["radius"][0] == p.robot.radius + 0.05 and k["alpha"][0] == p.controller.alpha and k["sampled"][0]
    # L⁻¹ of P = 2Q: L⁻ᵀL⁻¹ = P⁻¹
    li = np.array([[k["li00"][0], 0.0], [k["li10"][0], k["li11"][0]]])
    np.testing.assert_allclose(li.T @ li, np.linalg.inv(2.0 * np.asarray(p.controller.Q)), rtol=1e-12)


def test_compiled_rejects_mismatched_shapes() -> None:
    """The compiled loop does not check bounds, so every field's shape is checked before it (by name)."""
    rng = np.random.default_rng(7)
    batch = _batch(rng, 5, 3, 4)
    f = BatchedCBFQP(backend="compiled")
    with pytest.raises(ValueError, match="u_ref"):
        f.solve(batch, np.zeros((4, 2)))
    from dataclasses import replace

    with pytest.raises(ValueError, match="obstacle_velocities"):
        f.solve(replace(batch, obstacle_velocities=batch.obstacle_velocities[:, :2]), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="wall_mask"):
        f.solve(replace(batch, wall_mask=batch.wall_mask[:4]), np.zeros((5, 2)))


def test_engine_at_n1_equals_the_numpy_kernel() -> None:
    """The engine at N = 1 (on views of one SafetyState) gives the numpy oracle's answers, fallback included."""
    from oracles.batched_fallback import FALLBACK_NAMES
    from oracles.faces import engine_step

    from cbf_gym.control.engine import FilterEngine
    from cbf_gym.core.certificates import Walls
    from cbf_gym.safety_state import SafetyState

    engine = FilterEngine(Params(), 1)
    ref = BatchedCBFQP(backend="numpy")
    rng = np.random.default_rng(11)
    kinds = set()
    for trial in range(300):
        b = _batch(rng, 1, 8, 4)
        k, j = int(b.obstacle_mask[0].sum()), int(b.wall_mask[0].sum())
        om, wm = b.obstacle_mask[0], b.wall_mask[0]
        walls = None if trial % 3 == 0 or not j else Walls(b.wall_normals[0, wm], b.wall_offsets[0, wm])
        s = SafetyState(time=0.0, robot=b.robot[0], goal=np.zeros(3), robot_radius=0.25, lookahead=0.15,
                        obstacle_positions=b.obstacle_positions[0, om],
                        obstacle_velocities=b.obstacle_velocities[0, om], obstacle_radii=b.obstacle_radii[0, om],
                        previous_action=np.zeros(2), walls=walls, v_max=2.0, omega_max=1.5, dt=0.1)
        u = _proposals(rng, 1, ref.u_max)
        uu, ok, shortcut, fallback, active, min_h = engine_step(engine, s, u)
        r = ref.solve(SafetyBatch.stack([s]), u)
        assert (ok, shortcut, fallback) == (bool(r.ok[0]), bool(r.shortcut[0]), FALLBACK_NAMES[r.fallback[0]]), k
        np.testing.assert_allclose(uu, r.u[0], atol=1e-9, rtol=0)
        assert active == tuple(np.flatnonzero(r.active[0]).tolist())
        assert min_h == pytest.approx(float(r.min_h[0]), abs=1e-12)
        kinds.add("shortcut" if shortcut else fallback or "qp")
    assert {"shortcut", "qp", "maximin"} <= kinds


@pytest.mark.parametrize("seed", [3, 11])
def test_engine_clf_row_equals_clfcbfqp_on_daqp(seed: int) -> None:
    """The CLF row in the kernel (δ eliminated exactly: two 2-variable QPs) gives daqp's answers to the 3-variable QP.

    Random worlds and goals, so that both cases occur: the CLF condition met with δ = 0, and relaxed (δ > 0).
    """
    from dataclasses import replace

    from cbf_gym.control.controllers import CLFCBFQP
    from cbf_gym.control.engine import FilterEngine
    from cbf_gym.core.certificates import Walls

    rng = np.random.default_rng(seed)
    n = 300
    batch = _batch(rng, n, 4, 4)
    goal = np.column_stack((rng.uniform(-4.0, 4.0, (n, 2)), rng.uniform(-np.pi, np.pi, n)))
    near = rng.random(n) < 0.3  # goals close by: V small, the CLF often satisfiable
    goal[near, :2] = batch.robot[near, :2] + rng.normal(0.0, 0.2, (near.sum(), 2))
    batch = replace(batch, goal=goal)
    proposal = rng.uniform(-1.0, 1.0, (n, 2)) * np.array([2.0, 1.5])
    engine = FilterEngine(Params(), n, clf=True, on_infeasible="none")
    res = engine.step(batch, proposal)
    ref = CLFCBFQP(Params(), clf=True, shortcut=True, sampled_data=True)
    relaxed = satisfied = 0
    for i in range(n):
        om, wm = batch.obstacle_mask[i], batch.wall_mask[i]
        walls = Walls(batch.wall_normals[i][wm], batch.wall_offsets[i][wm]) if wm.any() else None
        r = ref.solve(batch.robot[i], goal[i], batch.obstacle_positions[i][om], batch.obstacle_velocities[i][om],
                      batch.obstacle_radii[i][om], proposal[i], walls)
        assert bool(res.ok[i]) == r.ok, i
        if not r.ok:
            assert np.isnan(res.delta[i])
            continue
        np.testing.assert_allclose(res.u[i], r.u, atol=2e-6, err_msg=f"world {i}")
        assert abs(res.delta[i] - max(r.delta, 0.0)) <= 1e-5 * (1.0 + abs(r.delta)), i
        relaxed += res.delta[i] > 1e-6
        satisfied += res.delta[i] == 0.0
    assert relaxed > 20 and satisfied > 20  # both branches exercised
