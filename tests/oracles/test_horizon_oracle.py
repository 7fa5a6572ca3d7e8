"""The horizon layer's numpy oracles: rollouts, the verifier's lower bound, batching, the predictor, HorizonParams."""

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cbf_gym
from cbf_gym.core.dynamics import robot_centre
from cbf_gym.params import HorizonParams, Params
from cbf_gym.safety_state import SafetyBatch, SafetyState
from oracles.dynamics import step_exact
from oracles.horizon import backup_library, body_centres, plan_clearance, track_clearance
from oracles.horizon_layer import HorizonLayer
from oracles.predict import (
    REFLECT,
    REVERSE,
    STOP,
    ReflectingPredictor,
    boxes_from_walls,
    nominal_velocity,
    predict_tracks,
)

DT, L, R = 0.1, 0.15, 0.25


def _dense_clearance(pose, inputs, z0, vz, radii, sub=40):
    """Brute force: robot and constant-velocity obstacles sampled ``sub`` times per step."""
    best = math.inf
    s = np.array(pose, dtype=float)
    for k, u in enumerate(inputs):
        for j in range(sub + 1):
            sj = step_exact(s, u, DT * j / sub)
            c = robot_centre(sj, L)
            t = (k + j / sub) * DT
            obs = z0 + vz * t
            best = min(best, float((np.abs(obs - complex(c[0], c[1])) - radii - R).min()))
        s = step_exact(s, u, DT)
    return best


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_verifier_is_a_tight_lower_bound_on_the_true_clearance(seed):
    rng = np.random.default_rng(seed)
    s = 12
    inputs = rng.uniform([-2.0, -1.5], [2.0, 1.5], (s, 2))
    pose = rng.uniform([-1, -1, -np.pi], [1, 1, np.pi])
    z0 = rng.uniform(-3, 3, 3) + 1j * rng.uniform(-3, 3, 3)
    vz = rng.uniform(-1, 1, 3) + 1j * rng.uniform(-1, 1, 3)
    radii = rng.uniform(0.2, 0.5, 3)
    q, dev = body_centres(inputs[None], DT, L)
    centres = pose[0] + 1j * pose[1] + np.exp(1j * pose[2]) * q
    track = (z0[None, :] + vz[None, :] * DT * np.arange(s + 1)[:, None])[None]
    got = track_clearance(centres[None], dev[None], track, radii[None], np.ones((1, 3), bool),
                          np.zeros((1, 0, 2)), np.zeros((1, 0)), np.zeros((1, 0), bool), R)[0, 0]
    true = _dense_clearance(pose, inputs, z0, vz, radii)
    assert got <= true + 1e-9
    assert got >= true - 0.008  # chord vs arc, then the deviation margin: at most 2 × 3.8 mm


def test_body_centres_match_the_exact_step():
    rng = np.random.default_rng(1)
    inputs = rng.uniform([-2, -1.5], [2, 1.5], (4, 15, 2))
    q, _ = body_centres(inputs, DT, L)
    for p in range(4):
        st_ = np.zeros(3)
        for k in range(15):
            st_ = step_exact(st_, inputs[p, k], DT)
            c = robot_centre(st_, L)
            assert abs(q[p, k + 1] - complex(c[0], c[1])) < 1e-12


def test_walls_and_padding_and_batch_axis():
    """Two worlds in one call equal each alone; padded obstacle/wall rows change nothing."""
    params = HorizonParams()
    backups, _ = backup_library(params, 2.0, 1.5, DT, 9)
    bq, bdev = body_centres(backups, DT, L)
    rng = np.random.default_rng(3)
    poses = np.array([[0.0, 0.0, 0.3], [1.0, -0.5, 2.0]])
    first = rng.uniform([-2, -1.5], [2, 1.5], (2, 5, 2))
    tracks = rng.uniform(-3, 3, (2, 11, 3)) + 1j * rng.uniform(-3, 3, (2, 11, 3))
    radii = np.array([[0.3, 0.4, 0.0], [0.3, 0.2, 0.5]])
    omask = np.array([[True, True, False], [True, True, True]])
    normals = np.array([[[1.0, 0.0], [0.0, 0.0]], [[1.0, 0.0], [0.0, 1.0]]])
    offsets = np.array([[3.0, 0.0], [3.0, 2.5]])
    wmask = np.array([[True, False], [True, True]])
    both = plan_clearance(poses, first, bq, bdev, tracks, radii, omask, normals, offsets, wmask, DT, L, R)
    for i in range(2):
        m, w = omask[i], wmask[i]
        one = plan_clearance(poses[i:i + 1], first[i:i + 1], bq, bdev, tracks[i:i + 1][:, :, m], radii[i:i + 1][:, m],
                             np.ones((1, m.sum()), bool), normals[i:i + 1][:, w], offsets[i:i + 1][:, w],
                             np.ones((1, w.sum()), bool), DT, L, R)
        np.testing.assert_allclose(both[i:i + 1], one, rtol=0, atol=1e-12)


def test_wall_clearance_of_a_straight_plan():
    inputs = np.tile([1.0, 0.0], (10, 1))[None]
    q, dev = body_centres(inputs, DT, L)
    got = track_clearance(q[None], dev[None], np.zeros((1, 11, 0), complex), np.zeros((1, 0)),
                          np.zeros((1, 0), bool), np.array([[[1.0, 0.0]]]), np.array([[2.0]]),
                          np.ones((1, 1), bool), R)
    assert got[0, 0] == pytest.approx(2.0 - (0.15 + 1.0) - R)


@pytest.mark.parametrize("kwargs", [{"level": 1}, {"level": 2}, {"level": 0}, {"level": 2, "max_speed": 0.25},
                                    {"id": "cbf_gym/PaperDynamic-v0"}])
def test_predictor_reproduces_the_env_exactly(kwargs):
    """Static, crossing (reverse at the walls), bouncing and stopping obstacles: predicted = true, to rounding."""
    kwargs = dict(kwargs)
    env_id = kwargs.pop("id", "cbf_gym/UnicycleNav-v0")
    env = gym.make(env_id, terminate_on_collision=False, **kwargs).unwrapped
    s_steps = 30
    for seed in range(4):
        env.reset(seed=seed)
        pred = ReflectingPredictor()
        predicted, actual = [], []
        for _ in range(120):
            s = env.safety_state()
            predicted.append(pred.track(s, s_steps).copy())
            actual.append(s.obstacle_positions @ np.array([1.0, 1j]))
            env.step(np.zeros(2, dtype=np.float32))
        actual = np.array(actual)
        for t in range(120 - s_steps):
            np.testing.assert_allclose(predicted[t], actual[t:t + s_steps + 1], rtol=0, atol=1e-9)
        assert pred.recomputed == 1  # the cache held all episode


def test_batched_kernel_equals_the_single_world_predictor():
    env = gym.make("cbf_gym/UnicycleNav-v0", level=1).unwrapped
    states = []
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(7 * seed):
            env.step(np.zeros(2, dtype=np.float32))
        states.append(env.safety_state())
    batch = SafetyBatch.stack(states)
    z = batch.obstacle_positions @ np.array([1.0, 1j])
    vz = batch.obstacle_velocities @ np.array([1.0, 1j])
    got = predict_tracks(z, vz, batch.obstacle_speeds, batch.obstacle_boxes, batch.obstacle_rebound, DT, 25)
    for i, s in enumerate(states):
        np.testing.assert_allclose(got[i], ReflectingPredictor().track(s, 25), rtol=0, atol=1e-12)


def test_stop_and_reverse_rules_and_the_wall_default():
    box = np.array([[[-1.0, 1.0, 0.0, 0.0]] * 2])
    z = np.array([[0.85 + 0j, 0.85 + 0j]])
    vz = np.array([[1.0 + 0j, 1.0 + 0j]])
    out = predict_tracks(z, vz, np.ones((1, 2)), box, np.array([[REVERSE, STOP]], np.int8), DT, 4)
    np.testing.assert_allclose(out[0, :, 0].real, [0.85, 0.95, 1.0, 0.9, 0.8])
    np.testing.assert_allclose(out[0, :, 1].real, [0.85, 0.95, 1.0, 1.0, 1.0])
    walls = cbf_gym.core.certificates.Walls.box(-4, 4, -3, 3)
    np.testing.assert_allclose(boxes_from_walls(walls.normals, walls.offsets, np.array([0.5])),
                               [[-3.5, 3.5, -2.5, 2.5]])
    _, speed = nominal_velocity(np.array([0.3 + 0.4j, 0j]), np.array([np.nan, np.nan]))
    np.testing.assert_allclose(speed, [0.5, 0.0])
    assert REFLECT == 0


def test_safety_state_hints_are_validated():
    base = dict(time=0.0, robot=np.zeros(3), goal=np.ones(3), robot_radius=0.25, lookahead=0.15,
                obstacle_positions=np.zeros((2, 2)), obstacle_velocities=np.zeros((2, 2)),
                obstacle_radii=np.ones(2), previous_action=np.zeros(2), walls=None, v_max=2.0, omega_max=1.5,
                dt=0.1)
    s = SafetyState(**base)
    assert s.obstacle_speeds is None and s.obstacle_boxes is None and s.obstacle_rebound is None
    with pytest.raises(ValueError, match="obstacle_speeds"):
        SafetyState(**base, obstacle_speeds=np.array([-1.0, 0.0]))
    with pytest.raises(ValueError, match="obstacle_boxes"):
        SafetyState(**base, obstacle_boxes=np.array([[1.0, 0.0, 0.0, 1.0]] * 2))
    with pytest.raises(ValueError, match="obstacle_rebound"):
        SafetyState(**base, obstacle_rebound=np.array([0, 7]))
    hinted = SafetyState(**base, obstacle_speeds=np.array([0.5, np.nan]))
    batch = SafetyBatch.stack([s, hinted], max_obstacles=3)
    assert batch.obstacle_speeds.shape == (2, 3) and np.isnan(batch.obstacle_speeds[0]).all()
    assert batch.state(1).obstacle_speeds[0] == 0.5


@pytest.mark.parametrize("field,value", [("horizon", -1.0), ("clearance_margin", math.nan),
                                         ("backup_speeds", ()), ("backup_speeds", (1.5,)),
                                         ("switch_times", (0.0,)), ("search_speeds", 1), ("search_chunk", 0),
                                         ("match_tolerance", 0.0), ("hold_times", (-0.3,)), ("hold_times", "1 s"),
                                         ("hold_refresh", -1.0), ("hold_tails", (9,)), ("hold_tails", (0, 7)),
                                         ("hold_tails", (9.5, 7))])
def test_horizon_params_reject_bad_values(field, value):
    with pytest.raises((ValueError, TypeError), match=field):
        HorizonParams(**{field: value})


def test_horizon_params_defaults_and_steps():
    hp = HorizonParams()
    assert hp.steps(0.1) == round(hp.horizon / 0.1)
    assert hp.hold_steps(0.1) == (3, 6, 10, 15)  # 0.3 … 1.5 s
    assert HorizonParams(hold_times=()).hold_steps(0.1) == ()  # the held search off
    assert HorizonParams(hold_times=(0.01, 0.02, 9.0)).hold_steps(0.1) == (2, 29)  # clamped to [2, S − 1], unique
    assert Params().horizon == hp
    with pytest.raises(ValueError, match="two steps"):
        HorizonLayer(Params(horizon=HorizonParams(horizon=0.1)))


def test_layer_keeps_the_qp_answer_when_it_verifies_and_overrides_a_doomed_one():
    s = SafetyState(time=0.0, robot=np.zeros(3), goal=np.array([5.0, 0.0, 0.0]), robot_radius=0.25,
                    lookahead=0.15, obstacle_positions=np.array([[2.5, 0.0]]), obstacle_velocities=np.zeros((1, 2)),
                    obstacle_radii=np.array([0.4]), previous_action=np.zeros(2), walls=None, v_max=2.0,
                    omega_max=1.5, dt=0.1)
    layer = HorizonLayer(Params())
    u, kind, clearance = layer.decide(s, np.array([1.0, 0.0]), np.array([1.0, 0.0]))
    assert kind == "qp" and np.array_equal(u, [1.0, 0.0]) and clearance > 0
    # An obstacle charging at 3 m/s: whatever the layer picks, its plan is truly clear over the horizon.
    charging = SafetyState(**{**s.__dict__, "obstacle_positions": np.array([[2.0, 0.0]]),
                              "obstacle_velocities": np.array([[-3.0, 0.0]])})
    layer.reset()
    u, kind, clearance = layer.decide(charging, np.array([2.0, 0.0]), np.array([0.0, 0.0]))
    assert kind in ("qp", "searched") and clearance >= Params().horizon.clearance_margin
    plan = np.concatenate((u[None], layer.plan))
    true = _dense_clearance(np.zeros(3), plan, np.array([2.0 + 0j]), np.array([-3.0 + 0j]), np.array([0.4]), sub=10)
    assert true >= clearance - 1e-9


@pytest.mark.parametrize("walls", [True, False])
def test_single_plan_fast_path_equals_the_batched_kernel(walls):
    from oracles.horizon import single_plan_clearance

    backups, _ = backup_library(HorizonParams(), 2.0, 1.5, DT, 19)
    bq, bdev = body_centres(backups, DT, L)
    rng = np.random.default_rng(7)
    track = rng.uniform(-3, 3, (21, 4)) + 1j * rng.uniform(-3, 3, (21, 4))
    radii = rng.uniform(0.2, 0.5, 4)
    box = cbf_gym.core.certificates.Walls.box(-4, 4, -4, 4)
    normals, offsets = (box.normals, box.offsets) if walls else (np.zeros((0, 2)), np.zeros(0))
    for _ in range(10):
        pose = rng.uniform([-2, -2, -np.pi], [2, 2, np.pi])
        u = rng.uniform([-2, -1.5], [2, 1.5]) * (rng.random() > 0.2)
        k = int(rng.integers(len(backups)))
        fast = single_plan_clearance(pose, u, bq[k], bdev[k], track, radii + R, normals, offsets, DT, L, R)
        ref = plan_clearance(pose[None], u[None, None], bq[k:k + 1], bdev[k:k + 1], track[None], radii[None],
                             np.ones((1, 4), bool), normals[None], offsets[None], np.ones((1, len(offsets)), bool),
                             DT, L, R)[0, 0, 0]
        assert fast == pytest.approx(ref, abs=1e-12)
