"""The compiled horizon layer against its numpy oracle (tests/oracles), formula by formula and decision by decision."""

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracles import horizon as ref
from oracles.horizon_layer import HorizonLayer as OracleLayer
from oracles.predict import ReflectingPredictor as OraclePredictor

import cbf_gym
from agents.adversarial import make_policy
from cbf_gym.control.engine import FilterEngine, one_world
from cbf_gym.control.horizon_kernels import PLAN_KINDS
from cbf_gym.control.horizon_layer import HorizonLayer
from cbf_gym.control.plan_geometry import (
    backup_library,
    body_centres,
    held_prefix_clearance,
    hold_clearance,
    plan_clearance,
    remaining_clearance,
    sequence_clearance,
)
from cbf_gym.control.predict import ReflectingPredictor
from cbf_gym.params import HorizonParams, Params

DT, L, R = 0.1, 0.15, 0.25
TOL = 1e-9
NO_GUARD = Params(horizon=HorizonParams(guard_unpredicted=False))


def _random_world(rng):
    """A random world for the verifier tests: M obstacles on a 20-step track, W walls, a pose and an input."""
    m, w = rng.integers(0, 5), rng.integers(0, 5)
    pose = rng.uniform([-1, -1, -np.pi], [1, 1, np.pi])
    track = (rng.uniform(-3, 3, (21, m)) + 1j * rng.uniform(-3, 3, (21, m))).cumsum(axis=0) * 0.1
    radii = rng.uniform(0.2, 0.5, m)
    normals = rng.normal(size=(w, 2))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = rng.uniform(2, 5, w)
    u = rng.uniform([-2, -1.5], [2, 1.5])
    return m, w, pose, track, radii, normals, offsets, u


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_body_centres_and_plan_clearance_equal_the_oracle(seed):
    rng = np.random.default_rng(seed)
    backups, _ = backup_library(HorizonParams(), 2.0, 1.5, DT, 19)
    bq, bdev = body_centres(backups, DT, L)
    oq, odev = ref.body_centres(backups, DT, L)
    np.testing.assert_allclose(bq, oq, rtol=0, atol=TOL)
    np.testing.assert_allclose(bdev, odev, rtol=0, atol=TOL)
    m, w, pose, track, radii, normals, offsets, u = _random_world(rng)
    want = ref.plan_clearance(pose[None], u[None, None], oq, odev, track[None], radii[None], np.ones((1, m), bool),
                              normals[None], offsets[None], np.ones((1, w), bool), DT, L, R)[0, 0]
    for k in range(len(backups)):
        got = plan_clearance(pose[0], pose[1], pose[2], u[0], u[1], bq[k], bdev[k], track, radii + R,
                             np.ones(m, bool), normals, offsets, np.ones(w, bool), DT, L, R, -math.inf)
        assert got == pytest.approx(want[k], abs=TOL) or (math.isinf(got) and got == want[k])
        cut = plan_clearance(pose[0], pose[1], pose[2], u[0], u[1], bq[k], bdev[k], track, radii + R,
                             np.ones(m, bool), normals, offsets, np.ones(w, bool), DT, L, R, 0.0)
        assert cut >= 0.0 if want[k] >= 0.0 else cut < 0.0  # a cutoff stops early only below it
    # a set of sequences from one pose: the oracle's track_clearance
    q, dev = ref.body_centres(backups, DT, L)
    centres = pose[0] + 1j * pose[1] + np.exp(1j * pose[2]) * q
    short = np.ascontiguousarray(track[:20])
    want = ref.track_clearance(centres[None], dev[None], short[None], radii[None], np.ones((1, m), bool),
                               normals[None], offsets[None], np.ones((1, w), bool), R)[0]
    out = np.empty(len(backups))
    sequence_clearance(pose, bq, bdev, short, radii + R, np.ones(m, bool), normals, offsets, np.ones(w, bool), R, out)
    np.testing.assert_allclose(out, want, rtol=0, atol=TOL)


def _held_world(seed):
    """A random world, the 20-step backup library and its body-frame centres, and the verifier's world arguments."""
    rng = np.random.default_rng(seed)
    backups, _ = backup_library(HorizonParams(), 2.0, 1.5, DT, 19)  # S = 20
    bq, bdev = body_centres(backups, DT, L)
    world = _random_world(rng)
    m, w, _pose, track, radii, normals, offsets, _u = world
    args = (track, radii + R, np.ones(m, bool), normals, offsets, np.ones(w, bool), DT, L, R)
    return rng, backups, bq, bdev, world, args


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_held_plan_clearance_equals_the_oracle_on_its_explicit_sequence(seed):
    """hold_clearance (an input held h steps, then a backup's first S − h) = the oracle's bound of that sequence.

    (h = 1 is plan_clearance, checked against the oracle above.)"""
    rng, backups, bq, bdev, (m, w, pose, track, radii, normals, offsets, u), args = _held_world(seed)
    for k in rng.choice(len(backups), 5, replace=False):
        for h in (1, 2, 7, 19):
            seq = np.concatenate((np.repeat(u[None], h, axis=0), backups[k][: 20 - h]))[None]
            q, dev = ref.body_centres(seq, DT, L)
            centres = pose[0] + 1j * pose[1] + np.exp(1j * pose[2]) * q
            want = ref.track_clearance(centres[None], dev[None], track[None], radii[None], np.ones((1, m), bool),
                                       normals[None], offsets[None], np.ones((1, w), bool), R)[0, 0]
            got = hold_clearance(pose[0], pose[1], pose[2], u[0], u[1], h, bq[k], bdev[k], *args, -math.inf)
            assert got == pytest.approx(want, abs=TOL) or (math.isinf(got) and got == want)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_held_prefix_bounds_every_plan_that_starts_with_it(seed):
    """The held search skips an input once it fails held h steps: the prefix's bound is never below the bound of the
    whole plan (any backup after it) nor of the same input held longer, and over all S steps it is hold_clearance."""
    rng, backups, bq, bdev, world, args = _held_world(seed)
    pose, u = world[2], world[7]
    for k in rng.choice(len(backups), 4, replace=False):
        for h in (1, 3, 7, 19):
            full = hold_clearance(pose[0], pose[1], pose[2], u[0], u[1], h, bq[k], bdev[k], *args, -math.inf)
            assert held_prefix_clearance(pose[0], pose[1], pose[2], u[0], u[1], h, bq[k], bdev[k], *args, -math.inf,
                                         20) == full
            prefix = held_prefix_clearance(pose[0], pose[1], pose[2], u[0], u[1], h, bq[k], bdev[k], *args, -math.inf,
                                           h)
            assert prefix >= full
            for longer in (h + 1, 19):
                if longer <= 19:
                    assert prefix >= hold_clearance(pose[0], pose[1], pose[2], u[0], u[1], longer, bq[k], bdev[k],
                                                    *args, -math.inf)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_remaining_plan_clearance_equals_the_oracle_with_and_without_standing_still_after_it(seed):
    """remaining_clearance of plan[start:] = the oracle's bound of that sequence; with stop_to_end, of that sequence
    followed by standing still (zero inputs) to the track's end."""
    rng = np.random.default_rng(seed)
    m, w, pose, track, radii, normals, offsets, _u = _random_world(rng)  # S = 20
    plan = rng.uniform([-2, -1.5], [2, 1.5], (19, 2))
    args = (track, radii + R, np.ones(m, bool), normals, offsets, np.ones(w, bool), DT, L, R)
    world = (radii[None], np.ones((1, m), bool), normals[None], offsets[None], np.ones((1, w), bool))
    for start in (0, 5, 18):
        for stop in (False, True):
            seq = plan[start:] if not stop else np.concatenate((plan[start:], np.zeros((start + 1, 2))))
            q, dev = ref.body_centres(seq[None], DT, L)
            centres = pose[0] + 1j * pose[1] + np.exp(1j * pose[2]) * q
            want = ref.track_clearance(centres[None], dev[None], track[None, : seq.shape[0] + 1], *world, R)[0, 0]
            got = remaining_clearance(pose[0], pose[1], pose[2], plan, start, *args, stop)[int(stop)]
            assert got == pytest.approx(want, abs=TOL) or (math.isinf(got) and got == want)


@pytest.mark.parametrize("kwargs", [{"level": 0}, {"level": 1}, {"level": 2}, {"level": 2, "motion": "waypoints"}])
def test_prediction_equals_the_oracle_on_every_level(kwargs):
    env = gym.make("cbf_gym/UnicycleNav-v0", **kwargs)
    env.reset(seed=3)
    mine, theirs = ReflectingPredictor(), OraclePredictor()
    for _ in range(60):
        s = env.unwrapped.safety_state()
        np.testing.assert_allclose(mine.track(s, 30), theirs.track(s, 30), rtol=0, atol=TOL)
        env.step(env.action_space.sample())


def _rollout(env_kwargs, policy, seed, steps, params=NO_GUARD):
    """Drive an env with the oracle layer's choices; yield (state, proposal, answer, solved) and both decisions."""
    env = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", **env_kwargs), horizon=0)
    obs, _ = env.reset(seed=seed)
    pi = make_policy(policy, env, seed)
    oracle = OracleLayer(params)
    layer = HorizonLayer(params, 1)
    engine = FilterEngine(params, 1, layer=layer)
    for _ in range(steps):
        s = env.unwrapped.safety_state()
        a = np.clip(pi.predict(obs)[0], -1, 1)
        proposed = a * env._u_max
        res = engine.step(one_world(s), proposed[None])
        answer, ok = res.answer[0].copy(), bool(res.ok[0])
        want = oracle.decide(s, proposed, answer, ok)
        yield want, (res.u[0].copy(), PLAN_KINDS[res.kind[0]], float(res.clearance[0]))
        obs, _, terminated, truncated, _ = env.env.step(want[0] / env._u_max)
        if terminated or truncated:
            return


@pytest.mark.slow
@pytest.mark.parametrize(("env_kwargs", "policy"), [
    ({"level": 2}, "random"), ({"level": 2}, "reverse-turn"), ({"level": 2}, "bang-bang"),
    ({"level": 1}, "reverse-ram"), ({"level": 0}, "ram"), ({"level": 2, "motion": "waypoints"}, "random"),
])
def test_layer_decisions_equal_the_oracle(env_kwargs, policy):
    kinds: dict[str, int] = {}
    for seed in range(4):
        for (u1, k1, c1), (u2, k2, c2) in _rollout(env_kwargs, policy, seed, 200):
            assert k2 == k1
            np.testing.assert_allclose(u2, u1, rtol=0, atol=TOL)
            assert c2 == pytest.approx(c1, abs=TOL) or c1 == c2
            kinds[k1] = kinds.get(k1, 0) + 1
    assert kinds.get("qp", 0) > 0
    if env_kwargs.get("level") == 2 and policy != "random":
        assert kinds.get("searched", 0) > 0  # the search branch was exercised, not only the common case


@pytest.mark.parametrize("hold_refresh", [0.0, 2.9])
def test_layer_decisions_equal_the_oracle_at_the_held_search_refresh_limits(hold_refresh):
    """hold_refresh 0: the held search runs only when standing still after the plan would not last (never without
    a plan); 2.9 s: almost always by the remaining length."""
    params = Params(horizon=HorizonParams(guard_unpredicted=False, hold_refresh=hold_refresh))
    kinds: dict[str, int] = {}
    for seed in range(2):
        for (u1, k1, c1), (u2, k2, c2) in _rollout({"level": 2}, "reverse-turn", seed, 150, params):
            assert k2 == k1
            np.testing.assert_allclose(u2, u1, rtol=0, atol=TOL)
            assert c2 == pytest.approx(c1, abs=TOL) or c1 == c2
            kinds[k1] = kinds.get(k1, 0) + 1
    assert kinds.get("searched", 0) > 0


def test_vector_layer_equals_n_single_oracles():
    n = 6
    envs = [cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=2), horizon=0) for _ in range(n)]
    obs = [e.reset(seed=100 + i)[0] for i, e in enumerate(envs)]
    kinds = ("reverse-turn", "bang-bang", "reverse-ram")
    pis = [make_policy(kinds[i % 3], e, 100 + i) for i, e in enumerate(envs)]
    oracles = [OracleLayer(NO_GUARD) for _ in range(n)]
    layer = HorizonLayer(NO_GUARD, n)
    engine = FilterEngine(NO_GUARD, n, layer=layer)
    searched = 0
    for _ in range(250):
        states = [e.unwrapped.safety_state() for e in envs]
        batch = cbf_gym.SafetyBatch.stack(states)
        proposed = np.stack([np.clip(p.predict(o)[0], -1, 1) for p, o in zip(pis, obs, strict=True)]) * envs[0]._u_max
        res = engine.step(batch, proposed)
        for i in range(n):
            u, kind, _ = oracles[i].decide(states[i], proposed[i], res.answer[i].copy(), bool(res.ok[i]))
            assert PLAN_KINDS[res.kind[i]] == kind
            np.testing.assert_allclose(res.u[i], u, rtol=0, atol=TOL)
            searched += kind == "searched"
        for i, e in enumerate(envs):
            obs[i], _, te, tr, _ = e.env.step(res.u[i] / e._u_max)
            if te or tr:
                obs[i] = e.reset(seed=200 + i)[0]
                oracles[i] = OracleLayer(NO_GUARD)
                layer.reset([i])
    assert searched > 0


@pytest.mark.slow
def test_guard_keeps_unpredicted_obstacles_in_the_one_step_safe_set():
    """Whenever the QP is solved, every executed input satisfies the rows of obstacles the rule cannot predict."""
    env = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=2, motion="waypoints"))
    checked = 0
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        assert np.isnan(env.unwrapped.safety_state().obstacle_speeds).all()  # the rule cannot predict loops
        pi = make_policy("ram", env, seed)
        for _ in range(150):
            a = pi.predict(obs)[0]
            obs, _, te, tr, info = env.step(a)
            res = env.engine.result
            if info["filter_feasible"]:
                m = env.unwrapped.safety_state().n_obstacles  # the rows: obstacles first, then the walls
                u = info["filter_executed"]
                slack = res.a_hat[0, :m] @ u - res.b_hat[0, :m]
                assert slack.min() >= -1e-7, (seed, info["filter_plan"], slack.min())
                checked += 1
            if te or tr:
                break
    assert checked > 100
