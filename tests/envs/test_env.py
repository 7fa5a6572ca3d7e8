"""UnicycleNavEnv: actions, observations, rewards, termination, collisions, safety state, pickling."""

from __future__ import annotations

import dataclasses
import math
import pickle
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from oracles.sweep import arc_deviation, step_clearance, swept_wall_clearance

import cbf_gym
from cbf_gym import CLFCBFQP, Params, SafetyState, SimParams, Walls, paper_static, simulate
from cbf_gym.envs import ENV_IDS, UnicycleNavEnv, register_envs
from cbf_gym.world.scenarios import LEVELS, random_scene

IDS = sorted(ENV_IDS)


def make_custom(**kwargs) -> UnicycleNavEnv:
    env = UnicycleNavEnv(**kwargs)
    env.reset(seed=0)
    return env


def test_registration() -> None:
    register_envs()  # idempotent
    register_envs()
    for env_id in IDS:
        assert gym.spec(env_id).max_episode_steps == SimParams().max_steps == 300
    assert "SafetyState" in cbf_gym.__all__


def test_make_with_module_prefix_without_import() -> None:
    code = ("import gymnasium as gym; env = gym.make('cbf_gym:cbf_gym/UnicycleNav-v0'); "
            "obs, _ = env.reset(seed=0); print(obs.shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert out.stdout.strip() == "(35,)"


def test_truncation_after_max_steps() -> None:
    env = gym.make("cbf_gym/PaperStatic-v0")
    env.reset(seed=0)
    for k in range(300):
        _, _, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        assert not terminated
        assert truncated is (k == 299)


def test_max_episode_steps_override() -> None:
    env = gym.make("cbf_gym/PaperDynamic-v0", max_episode_steps=10)
    env.reset(seed=0)
    truncated = [env.step(np.zeros(2, np.float32))[3] for _ in range(10)]
    assert truncated == [False] * 9 + [True]


def test_action_scaling_and_clipping() -> None:
    env = make_custom(start=(0, 0, 0), goal=(5, 0, 0))
    obs, *_ = env.step(np.array([5.0, -7.0], np.float32))  # clipped to (1, -1)
    s = env.safety_state()
    assert s.previous_action.tolist() == [2.0, -1.5]  # physical (v_max, -omega_max)
    assert obs[3:5].tolist() == [1.0, -1.0]
    ref = make_custom(start=(0, 0, 0), goal=(5, 0, 0))
    ref.step(np.array([1.0, -1.0]))
    np.testing.assert_array_equal(ref.safety_state().robot, s.robot)
    np.testing.assert_allclose(s.robot[2], -0.15)  # ω dt


@pytest.mark.parametrize("action", [np.array([np.nan, 0.0]), [np.inf, 0.0], np.zeros(3), np.zeros((1, 2)),
                                    "ab", None, [[1.0, 2.0]], np.array([0.0, -np.inf], np.float32)])
def test_bad_actions_raise_and_leave_state(action: object) -> None:
    env = make_custom(scenario="dynamic")
    env.step(np.array([0.5, 0.1]))
    before = env.safety_state()
    with pytest.raises(ValueError):
        env.step(action)  # type: ignore[arg-type]
    after = env.safety_state()
    for name in ("robot", "obstacle_positions", "obstacle_velocities", "previous_action"):
        np.testing.assert_array_equal(getattr(before, name), getattr(after, name))
    assert before.time == after.time
    ref = make_custom(scenario="dynamic")
    ref.step(np.array([0.5, 0.1]))
    np.testing.assert_array_equal(env.step(np.array([0.3, 0.3]))[0], ref.step(np.array([0.3, 0.3]))[0])


def test_step_before_reset_raises() -> None:
    with pytest.raises(gym.error.ResetNeeded):
        UnicycleNavEnv().step(np.zeros(2))
    with pytest.raises(gym.error.ResetNeeded):
        UnicycleNavEnv().safety_state()


def test_return_types_and_info_keys() -> None:
    env = gym.make("cbf_gym/UnicycleNav-v0")
    obs, info0 = env.reset(seed=3)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
    assert set(info) == set(info0) == {"cost", "collision", "is_success", "min_clearance", "distance_to_goal", "time"}
    assert type(info["cost"]) is float and type(info["collision"]) is bool and type(info["is_success"]) is bool
    assert info["time"] == pytest.approx(0.1)


def test_observation_contents() -> None:
    env = UnicycleNavEnv(start=(1, 1, math.pi / 2), goal=(1, 3, 0), obstacles=[
        {"position": (3, 1), "radius": 0.3, "velocity": (0.0, 0.5)}], arena=(-2, 6, -2, 6))
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[0:2], [2.0, 0.0], atol=1e-6)  # goal straight ahead
    np.testing.assert_allclose(obs[2], -math.pi / 2, atol=1e-6)
    np.testing.assert_allclose(obs[5:7], [0.0, 1.0], atol=1e-6)
    cx, cy, r = 1.0, 1.15, 0.25  # robot centre, l ahead of the rear axle
    np.testing.assert_allclose(obs[7:11], [6 - cx - r, cx + 2 - r, 6 - cy - r, cy + 2 - r], atol=1e-6)
    np.testing.assert_allclose(obs[11:17], [-0.15, -2.0, 0.5, 0.0, 0.3, 1.0], atol=1e-6)  # robot frame
    assert np.all(obs[17:] == 0.0)  # padding: K = 4 slots, one obstacle


def test_observation_orders_nearest_first_and_clips() -> None:
    env = UnicycleNavEnv(start=(0, 0, 0), goal=(30, 0, 0), k_nearest=2, obstacles=[
        {"position": (4, 0), "radius": 0.3}, {"position": (2, 1), "radius": 0.3}, {"position": (0, -3), "radius": 0.8}])
    obs, _ = env.reset(seed=0)
    assert obs.shape == (11 + 12,)
    np.testing.assert_allclose(obs[11:13], [1.85, 1.0], atol=1e-6)
    np.testing.assert_allclose(obs[17:19], [-0.15, -3.0], atol=1e-6)
    assert obs in env.observation_space
    for _ in range(250):  # drive far out of the scene: entries clip at the bounds
        obs, *_ = env.step(np.array([1.0, 0.0]))
    assert obs in env.observation_space and obs[0] <= env.observation_space.high[0]


def test_rewards_success_and_termination() -> None:
    env = make_custom(start=(0, 0, 0), goal=(0.15, 0, 0))
    _, reward, terminated, _, info = env.step(np.array([0.75, 0.0]))  # v = 1.5 m/s: lands on the goal
    assert info["is_success"] and terminated and not info["collision"]
    assert reward == pytest.approx(1.0 * 0.15 - 0.01 + 10.0)
    env = make_custom(start=(0, 0, 0), goal=(5, 0, 0), progress_weight=2.0, time_penalty=0.5)
    _, reward, terminated, _, _ = env.step(np.array([1.0, 0.0]))
    assert reward == pytest.approx(2.0 * 0.2 - 0.5) and not terminated


def test_collision_cost_and_configurable_termination() -> None:
    scene = {"start": (0, 0, 0), "goal": (5, 0, 0), "obstacles": [{"position": (1.5, 0), "radius": 0.4}]}
    for terminate in (True, False):
        env = make_custom(scenario=scene, terminate_on_collision=terminate, collision_penalty=3.0)
        infos = [env.step(np.array([1.0, 0.0]))[1:] for _ in range(6)]
        reward, terminated, _, info = infos[3]  # centre 0.15 + 4·0.2 = 0.95 > 1.5 − 0.65
        assert [i[3]["collision"] for i in infos[:3]] == [False] * 3
        assert info["collision"] and info["cost"] == 1.0 and info["min_clearance"] < 0
        assert reward == pytest.approx(0.2 - 0.01 - 3.0)
        assert terminated is terminate
        if not terminate:
            assert all(i[3]["cost"] == 1.0 for i in infos[3:])


def test_leaving_the_arena_is_a_collision() -> None:
    env = gym.make("cbf_gym/UnicycleNav-v0", n_obstacles=0)
    env.reset(seed=1)
    walls = env.unwrapped.safety_state().walls
    assert isinstance(walls, Walls) and walls.offsets.tolist() == [4.0, 4.0, 4.0, 4.0]
    for _ in range(300):
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0], np.float32))
        if terminated or truncated:
            break
    assert terminated and info["collision"] and info["cost"] == 1.0 and not info["is_success"]
    assert UnicycleNavEnv("static").reset(seed=0) and UnicycleNavEnv("static").source.arena is None


def test_fast_pass_through_is_detected() -> None:
    """An obstacle at 200 m/s crosses the robot within one step; both ends of the step are clear."""
    scene = {"start": (0, 0, 0), "goal": (5, 0, 0),
             "obstacles": [{"position": (0.5, -10.7), "radius": 0.3, "velocity": (0.0, 200.0)}]}
    env = make_custom(scenario=scene)
    start = env.safety_state()
    _, _, terminated, _, info = env.step(np.zeros(2))
    end = env.safety_state()
    gap = np.hypot(*(end.obstacle_positions[0] - end.robot_centre)) - 0.55
    assert gap > 8.0  # end points far apart ...
    assert info["collision"] and terminated  # ... yet the sweep caught the pass
    assert info["min_clearance"] == pytest.approx(0.35 - 0.55, abs=1e-12)  # exact closest approach
    coarse = step_clearance(start.robot, np.zeros(2), 0.1, 0.15, 0.25, start.obstacle_positions,
                            end.obstacle_positions, start.obstacle_radii)
    assert coarse[0] > 0  # the core's 10-sample reference misses it


@pytest.mark.parametrize("arena, speed", [(30.0, None), (6.0, 3.0)])
def test_min_clearance_matches_dense_reference(arena: float, speed: float | None) -> None:
    """During-step clearance against a 2000-sample reference: within the arc-to-chord bound.

    The reference moves each obstacle linearly from its start to its end position, the true motion
    (sampled): also in a small arena with fast obstacles, where many steps end on a bounce.
    """
    rng = np.random.default_rng(0)
    env = UnicycleNavEnv(level=2, arena_size=(arena, arena), n_obstacles=6, max_speed=speed,
                         terminate_on_collision=False)
    env.reset(seed=4)
    worst, bounces = 0.0, 0
    for _ in range(60):
        s0 = env.safety_state()
        a = rng.uniform(-1, 1, 2)
        info = env.step(a)[4]
        s1 = env.safety_state()
        bounces += int(np.any(s1.obstacle_velocities * s0.obstacle_velocities < 0))
        u = s1.previous_action
        ref = step_clearance(s0.robot, u, 0.1, 0.15, 0.25, s0.obstacle_positions, s1.obstacle_positions,
                             s0.obstacle_radii, substeps=2000).min()
        ref = min(ref, swept_wall_clearance(s0.robot, u[0], u[1], 0.1, 0.15, 0.25, s0.walls.normals,
                                            s0.walls.offsets, 2000).min())
        bound = arc_deviation(u[0], u[1], 0.1, 0.15) + 1e-6
        worst = max(worst, abs(info["min_clearance"] - ref) / bound)
    assert worst <= 1.0
    assert bounces > (10 if speed else -1)


def test_obstacles_move_linearly_at_the_reported_velocity() -> None:
    """Sampled motion in the env: each step moves every obstacle by safety_state's velocity × dt."""
    for kwargs in ({"level": 1}, {"level": 2}, {"level": 2, "max_speed": 4.0, "arena_size": (6.0, 6.0)},
                   {"motion": "waypoints", "max_speed": 2.0}):
        env = UnicycleNavEnv(**kwargs, n_obstacles=6, terminate_on_collision=False)
        env.reset(seed=2)
        x0, x1, y0, y1 = env.source.arena
        for _ in range(150):
            s0 = env.safety_state()
            env.step(np.zeros(2))
            s1 = env.safety_state()
            moved = s1.obstacle_positions - s0.obstacle_positions
            np.testing.assert_allclose(moved, s0.obstacle_velocities * s0.dt, rtol=0, atol=1e-12)
            lo = s1.obstacle_positions - s1.obstacle_radii[:, None]
            hi = s1.obstacle_positions + s1.obstacle_radii[:, None]
            assert np.all(lo >= [x0 - 1e-12, y0 - 1e-12]) and np.all(hi <= [x1 + 1e-12, y1 + 1e-12])


def test_filter_safe_when_an_obstacle_reverses_mid_step() -> None:
    """Regression: obstacle 0 of this scene reverses at its path's end near step 213. When it did so
    inside a step, the filter's constant-velocity ∂h/∂t was wrong and the robot was hit with every QP
    feasible; with sampled motion the reversal happens at a step boundary."""
    from agents.factory import make_env
    from agents.policies import CLFPolicy

    env = make_env("cbf_gym/UnicycleNav-v0", filtered=True)
    policy = CLFPolicy(env)
    obs, _ = env.reset(seed=5)
    infeasible = 0
    for _ in range(300):
        action, _ = policy.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        infeasible += not info["filter_feasible"]
        assert not (info["collision"] and infeasible == 0)
        if terminated or truncated:
            break


def test_safety_state_is_a_read_only_snapshot() -> None:
    env = gym.make("cbf_gym/PaperDynamic-v0")
    env.reset(seed=0)
    s = env.unwrapped.safety_state()
    assert isinstance(s, SafetyState) and s.n_obstacles == 2 and s.walls is None
    assert (s.robot_radius, s.lookahead, s.v_max, s.omega_max, s.dt) == (0.25, 0.15, 2.0, 1.5, 0.1)
    for name in ("robot", "goal", "obstacle_positions", "obstacle_velocities", "obstacle_radii", "previous_action"):
        arr = getattr(s, name)
        assert arr.dtype == np.float64 and not arr.flags.writeable
    np.testing.assert_allclose(s.obstacle_velocities, [[-0.5, 0.0], [-0.5, 0.0]])
    env.step(np.array([0.5, 0.5], np.float32))
    assert s.time == 0.0 and s.previous_action.tolist() == [0.0, 0.0]  # snapshots never change
    with pytest.raises(AttributeError):
        s.time = 1.0  # type: ignore[misc]
    checked = SafetyState(**{f.name: getattr(s, f.name) for f in dataclasses.fields(SafetyState)})
    for f in dataclasses.fields(SafetyState):  # the env's fast snapshot passes full validation
        a, b = getattr(checked, f.name), getattr(s, f.name)
        assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b
    source = open(cbf_gym.safety_state.__file__).read()
    assert "gymnasium" not in source and "import gym" not in source


def test_determinism_and_seeding() -> None:
    for env_id in IDS:
        runs = []
        for _ in range(2):
            env = gym.make(env_id)
            env.action_space.seed(1)
            trace = [env.reset(seed=42)]
            for _ in range(60):
                out = env.step(env.action_space.sample())
                trace.append(out)
                if out[2] or out[3]:
                    trace.append(env.reset())
            runs.append(trace)
        for a, b in zip(*runs, strict=True):
            np.testing.assert_array_equal(a[0], b[0])
            assert a[1:] == b[1:]
    env = UnicycleNavEnv()
    starts = {tuple(env.reset(seed=s)[0].tolist()) for s in range(5)}
    assert len(starts) == 5
    env.reset(seed=9)
    expected = random_scene(np.random.default_rng(9), LEVELS[1], Params().robot)
    np.testing.assert_array_equal(env.safety_state().robot[:2], expected.start[:2])


def test_pickle_mid_episode() -> None:
    env = gym.make("cbf_gym/UnicycleNav-v0", render_mode="rgb_array", level=2)
    env.reset(seed=7)
    env.action_space.seed(0)
    for _ in range(15):
        env.step(env.action_space.sample())
    env.render()
    clone = pickle.loads(pickle.dumps(env))
    actions = [env.action_space.sample() for _ in range(30)]
    for a in actions:
        o1, r1, t1, tr1, i1 = env.step(a)
        o2, r2, t2, tr2, i2 = clone.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert (r1, t1, tr1, i1) == (r2, t2, tr2, i2)
        if t1 or tr1:
            break
    assert clone.render().shape == (480, 480, 3)


def test_constructor_validation() -> None:
    for kwargs, error in [
        ({"scenario": "maze"}, ValueError),
        ({"scenario": "static", "level": 2}, ValueError),
        ({"scenario": "static", "start": (0, 0, 0)}, ValueError),
        ({"arena": (0, 1, 0, 1)}, ValueError),
        ({"level": 5}, ValueError),
        ({"k_nearest": -1}, ValueError),
        ({"collision_penalty": -1.0}, ValueError),
        ({"time_penalty": float("nan")}, ValueError),
        ({"render_mode": "ascii"}, ValueError),
        ({"params": {"dt": 0.1}}, TypeError),
        ({"scenario": 3}, ValueError),
        ({"start": (0, 0, 0), "goal": (1, 1, 0), "obstacles": [{"position": (0.2, 0), "radius": 0.2}]}, ValueError),
        ({"radius_range": (3.0, 3.5)}, ValueError),  # cannot be placed: fails at construction, not reset
    ]:
        with pytest.raises(error):
            UnicycleNavEnv(**kwargs)


def test_goal_tolerance_sources() -> None:
    assert UnicycleNavEnv().goal_tolerance == LEVELS[1].goal_tolerance == 0.3
    assert UnicycleNavEnv(goal_tolerance=0.5).goal_tolerance == 0.5
    assert UnicycleNavEnv("dynamic").goal_tolerance == SimParams().goal_tolerance == 0.1
    env = make_custom(start=(0, 0, 0), goal=(0.35, 0, 0))  # fixed scene: the paper's 0.1 m
    assert not env.step(np.array([0.75, 0.0]))[2]  # 0.2 m short: not arrived
    with pytest.raises(ValueError, match="goal_tolerance"):
        UnicycleNavEnv(goal_tolerance=-1.0)


def test_params_flow_through() -> None:
    params = Params(sim=SimParams(dt=0.05, t_max=10.0, goal_tolerance=0.3))
    env = UnicycleNavEnv("static", params=params)
    assert env.metadata["render_fps"] == pytest.approx(20.0)
    assert UnicycleNavEnv.metadata["render_fps"] == pytest.approx(10.0)
    env.reset(seed=0)
    env.step(np.array([1.0, 0.0]))
    assert env.safety_state().robot[0] == pytest.approx(2.0 * 0.05)
    assert env.safety_state().dt == 0.05


def test_paper_controller_reaches_goal_through_safety_state() -> None:
    """The core's CLF-CBF-QP, fed only by safety_state(), drives PaperStatic-v0 to the goal safely."""
    env = gym.make("cbf_gym/PaperStatic-v0")
    env.reset(seed=0)
    controller = CLFCBFQP()
    for _ in range(300):
        s = env.unwrapped.safety_state()
        res = controller.solve(s.robot, s.goal, s.obstacle_positions, s.obstacle_velocities, s.obstacle_radii,
                               s.previous_action, walls=s.walls)
        u = res.u if res.ok else np.zeros(2)
        _, _, terminated, truncated, info = env.step(u / s.u_max)
        assert not info["collision"]
        if terminated or truncated:
            break
    assert info["is_success"]
    reference = simulate(paper_static())
    assert info["time"] == pytest.approx(reference.time_to_goal, abs=0.3)
