"""UnicycleNavVectorEnv: the same worlds as N single envs (next-step autoreset emulated), and the vector API."""

from __future__ import annotations

import copy
import pickle
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from gymnasium.wrappers import TimeLimit

import cbf_gym
from cbf_gym.envs import UnicycleNavEnv, UnicycleNavVectorEnv
from cbf_gym.safety_state import SafetyBatch
from cbf_gym.world.obstacles import Bouncing, MotionModel, Obstacle
from cbf_gym.world.scenarios import Scenario

ATOL = 1e-9  # the kernels against the numpy oracle; the vector env against single envs is exact (atol 0)
CUSTOM: dict[str, Any] = {
    "start": (-3.0, -3.0, 0.3), "goal": (3.0, 3.0, 0.0), "arena": (-4.0, 4.0, -4.0, 4.0),
    "obstacles": [
        {"position": (0.0, 0.0), "radius": 0.5},
        {"position": (-2.0, 1.0), "radius": 0.3, "velocity": (0.3, -0.2)},
        {"position": (1.0, -2.0), "radius": 0.4, "velocity": (0.9, 0.7), "bounce": True},
        {"waypoints": [(-3.0, 2.0), (2.0, 2.5), (0.5, -1.0)], "speed": 0.8, "radius": 0.3, "loop": True},
        {"waypoints": [(2.5, -3.0), (2.5, 3.0)], "speed": 0.7, "radius": 0.35, "offset": 1.3},
        {"waypoints": [(-1.0, -3.5), (3.5, -3.5), (3.5, -2.0)], "speed": 0.6, "radius": 0.25,
         "stop_at_end": True},
    ],
}
# every level and motion, a custom scene with every motion model, the paper's scenes
CASES: dict[str, dict[str, Any]] = {
    "level0": {"level": 0},
    "level1": {"level": 1},
    "level2": {"level": 2},
    "waypoints": {"level": 1, "motion": "waypoints"},
    "custom": CUSTOM,
    "static": {"scenario": "static"},
    "dynamic": {"scenario": "dynamic"},
    # other parameters flow through: no obstacles observed, a finer control period, K above M, no obstacles
    "k0_dt05": {"level": 2, "k_nearest": 0, "params": cbf_gym.Params(sim=cbf_gym.SimParams(dt=0.05))},
    "k10_weights": {"level": 1, "k_nearest": 10, "progress_weight": 2.0, "time_penalty": 0.3},
    "no_obstacles": {"level": 1, "n_obstacles": 0},
}
BATCH_FIELDS = ("time", "robot", "goal", "obstacle_positions", "obstacle_velocities", "obstacle_radii",
                "obstacle_mask", "previous_action", "wall_normals", "wall_offsets", "wall_mask", "obstacle_speeds",
                "obstacle_boxes", "obstacle_rebound")


def singles(n: int, max_steps: int, **kwargs: Any) -> SyncVectorEnv:
    """N single envs under their TimeLimit, next-step autoreset by Gymnasium's SyncVectorEnv (the reference)."""
    return SyncVectorEnv([lambda: TimeLimit(UnicycleNavEnv(**kwargs), max_steps) for _ in range(n)],
                         autoreset_mode=AutoresetMode.NEXT_STEP)


def assert_batch_equal(batch: SafetyBatch, ref: SafetyBatch, atol: float = ATOL) -> None:
    for name in BATCH_FIELDS:
        got, want = getattr(batch, name), getattr(ref, name)
        assert want is not None, name  # the single env fills the optional motion hints; so must we
        assert got.shape == want.shape, name
        if got.dtype.kind in "bi":
            np.testing.assert_array_equal(got, want, err_msg=name)
        else:
            np.testing.assert_allclose(got, want, rtol=0, atol=atol, equal_nan=True, err_msg=name)
    for name in ("robot_radius", "lookahead", "v_max", "omega_max", "dt"):
        assert getattr(batch, name) == getattr(ref, name)


def assert_info_equal(info: dict[str, Any], ref: dict[str, Any], atol: float = ATOL) -> None:
    assert sorted(info) == sorted(ref)
    for key, want in ref.items():
        got = info[key]
        if key.startswith("_") or np.asarray(want).dtype == bool:
            np.testing.assert_array_equal(got, want, err_msg=key)
        else:
            np.testing.assert_allclose(np.asarray(got, dtype=np.float64), np.asarray(want, dtype=np.float64),
                                       rtol=0, atol=atol, err_msg=key)


def run_against_singles(kwargs: dict[str, Any], n: int = 3, steps: int = 160, max_steps: int = 45,
                        seed: int = 11, atol: float = 0.0) -> dict[str, int]:
    """Step both with the same random actions; compare everything (exactly by default); count what happened."""
    envs = UnicycleNavVectorEnv(num_envs=n, max_episode_steps=max_steps, **kwargs)
    ref = singles(n, max_steps, **kwargs)
    obs, info = envs.reset(seed=seed)
    ref_obs, ref_info = ref.reset(seed=seed)
    np.testing.assert_array_equal(obs, ref_obs)
    assert_info_equal(info, ref_info, atol)
    rng = np.random.default_rng(seed)
    seen = {"terminated": 0, "truncated": 0, "collision": 0, "autoreset": 0}
    velocities = []
    for t in range(steps):
        batch = envs.safety_batch()
        assert_batch_equal(batch, SafetyBatch.stack([e.unwrapped.safety_state() for e in ref.envs],
                                                    max_obstacles=batch.obstacle_positions.shape[1]), atol)
        velocities.append(batch.obstacle_velocities)
        # full-speed random actions (they collide), sometimes beyond the box (clipped), sometimes still
        actions = rng.uniform(-1.3, 1.3, (n, 2)).astype(np.float32)
        actions[rng.random(n) < 0.2] = 0.0
        was_done = envs.prev_done.copy()
        out, ref_out = envs.step(actions), ref.step(actions)
        np.testing.assert_allclose(out[0], ref_out[0], rtol=0, atol=1e-6 if atol else 0.0, err_msg=f"obs at step {t}")
        np.testing.assert_allclose(out[1], ref_out[1], rtol=0, atol=atol, err_msg=f"reward at step {t}")
        np.testing.assert_array_equal(out[2], ref_out[2], err_msg=f"terminated at step {t}")
        np.testing.assert_array_equal(out[3], ref_out[3], err_msg=f"truncated at step {t}")
        assert_info_equal(out[4], ref_out[4], atol)
        assert out[0].dtype == np.float32 and envs.observation_space.contains(out[0])
        seen["terminated"] += int(out[2].sum())
        seen["truncated"] += int(out[3].sum())
        seen["collision"] += int(out[4]["collision"].sum())
        seen["autoreset"] += int(was_done.sum())
        assert np.all(out[1][was_done] == 0.0) and not out[2][was_done].any() and not out[3][was_done].any()
    seen["velocities"] = np.stack(velocities)  # type: ignore[assignment]
    return seen


@pytest.mark.parametrize("case", sorted(CASES))
def test_matches_single_envs(case: str) -> None:
    seen = run_against_singles(CASES[case])
    assert seen["autoreset"] >= 2  # several episodes per world, reset inside step
    assert seen["truncated"] + seen["terminated"] >= 2


@pytest.mark.parametrize("case", ["custom", "dynamic"])
def test_matches_single_envs_over_long_episodes_with_every_event(case: str) -> None:
    """Long enough for bounces, corners, ping-pong reversals and stops (collisions do not end episodes)."""
    seen = run_against_singles({**CASES[case], "terminate_on_collision": False}, n=2, steps=240, max_steps=110)
    v = seen["velocities"][:110, 0]  # world 0's first episode, (T, M, 2)
    speed = np.hypot(v[..., 0], v[..., 1])
    if case == "dynamic":  # both segments end (3.2 m and 4.7 m at 0.5 m/s) and the obstacles stop
        assert (speed[0] > 0).all() and (speed[-1] == 0).all()
    else:
        assert (np.diff(np.sign(v[:, 2]), axis=0) != 0).any()  # the bouncing disc reflected
        assert (np.abs(np.diff(v[:, 3], axis=0)) > 1e-6).any()  # the loop turned a corner
        assert (np.diff(np.sign(v[:, 4, 1])) != 0).any()  # the ping-pong reversed
        assert speed[-1, 5] == 0.0 and speed[0, 5] > 0  # the stopping path ended


def test_matches_single_envs_with_collisions_and_no_termination() -> None:
    seen = run_against_singles({"level": 2, "terminate_on_collision": False}, n=4, steps=120, max_steps=60)
    assert seen["collision"] > 0 and seen["truncated"] >= 4


def test_make_vec_uses_the_native_env_with_the_registered_kwargs() -> None:
    for env_id, scenario in (("cbf_gym/UnicycleNav-v0", "random"), ("cbf_gym/PaperStatic-v0", "static"),
                             ("cbf_gym/PaperDynamic-v0", "dynamic")):
        envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="vector_entry_point", k_nearest=2)
        assert isinstance(envs.unwrapped, UnicycleNavVectorEnv)
        assert envs.unwrapped.max_episode_steps == cbf_gym.SimParams().max_steps
        assert envs.single_observation_space.shape == (11 + 6 * 2,)
        single = gym.make(env_id, k_nearest=2)
        obs, _ = envs.reset(seed=5)
        ref, _ = single.reset(seed=5)
        np.testing.assert_array_equal(obs[0], ref)
        assert (envs.unwrapped.source.fixed is None) == (scenario == "random")
    envs = gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=2, vectorization_mode="vector_entry_point",
                        max_episode_steps=3, level=0)
    envs.reset(seed=0)
    truncated = [envs.step(np.zeros((2, 2), dtype=np.float32))[3] for _ in range(3)]
    assert truncated[-1].all() and not truncated[0].any()


def test_metadata_spaces_and_types() -> None:
    envs = UnicycleNavVectorEnv(num_envs=4, level=1)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.action_space == gym.spaces.Box(-1.0, 1.0, (4, 2), np.float32)
    assert envs.single_action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert envs.observation_space.shape == (4, 35)
    obs, info = envs.reset(seed=0)
    assert obs.shape == (4, 35) and obs.dtype == np.float32
    obs2, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
    assert reward.dtype == np.float64 and terminated.dtype == truncated.dtype == np.bool_
    assert all(info[f"_{k}"].all() for k in ("cost", "collision", "is_success", "min_clearance",
                                               "distance_to_goal", "time"))
    obs2[:] = 0.0  # returned arrays are the caller's
    assert not np.array_equal(envs.step(np.zeros((4, 2), np.float32))[0], obs2)


def test_gymnasium_vector_wrappers_accept_it() -> None:
    envs = gym.wrappers.vector.RecordEpisodeStatistics(UnicycleNavVectorEnv(num_envs=3, level=2,
                                                                            max_episode_steps=20))
    envs = gym.wrappers.vector.NormalizeObservation(envs)
    envs.reset(seed=0)
    episodes = 0
    for _ in range(45):
        *_, info = envs.step(envs.action_space.sample())
        if "episode" in info:
            episodes += int(info["_episode"].sum())
    assert episodes >= 3


def test_seeding_each_world_as_a_single_env() -> None:
    envs = UnicycleNavVectorEnv(num_envs=3, level=2)
    obs, _ = envs.reset(seed=[7, None, 9])
    np.testing.assert_array_equal(obs[0], UnicycleNavEnv(level=2).reset(seed=7)[0])
    np.testing.assert_array_equal(obs[2], UnicycleNavEnv(level=2).reset(seed=9)[0])
    again, _ = envs.reset(seed=7)
    np.testing.assert_array_equal(again[0], obs[0])
    np.testing.assert_array_equal(again[1], UnicycleNavEnv(level=2).reset(seed=8)[0])
    # a seedless reset continues each world's generator, as the single env's reset(seed=None)
    single = UnicycleNavEnv(level=2)
    single.reset(seed=8)
    np.testing.assert_array_equal(envs.reset()[0][1], single.reset()[0])


def test_partial_reset_with_reset_mask() -> None:
    envs = UnicycleNavVectorEnv(num_envs=3, level=1)
    first, _ = envs.reset(seed=0)
    for _ in range(5):
        moved, *_ = envs.step(np.full((3, 2), 0.5, dtype=np.float32))
    obs, info = envs.reset(seed=0, options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(obs[1], first[1])
    np.testing.assert_array_equal(obs[[0, 2]], moved[[0, 2]])
    assert info["time"].tolist() == [0.5, 0.0, 0.5]
    with pytest.raises(ValueError, match="reset_mask"):
        envs.reset(options={"reset_mask": np.zeros(3, dtype=bool)})


@pytest.mark.parametrize("actions", [np.zeros((3, 2)), np.zeros((2, 1)), np.zeros(4), [[0.0, np.nan]] * 2,
                                     [[0.0, 0.0], [np.inf, 0.0]], "fast"])
def test_bad_actions_raise_before_anything_moves(actions: Any) -> None:
    envs = UnicycleNavVectorEnv(num_envs=2, scenario="dynamic")
    envs.reset(seed=0)
    before = envs.safety_batch()
    with pytest.raises(ValueError, match="actions"):
        envs.step(actions)
    assert_batch_equal(envs.safety_batch(), before)


def test_constructor_and_reset_validation() -> None:
    for bad in (0, -1, True, 2.5):
        with pytest.raises(ValueError, match="num_envs"):
            UnicycleNavVectorEnv(num_envs=bad)
    with pytest.raises(ValueError, match="max_episode_steps"):
        UnicycleNavVectorEnv(num_envs=2, max_episode_steps=0)
    with pytest.raises(ValueError, match="level"):  # validated by the single env's rules
        UnicycleNavVectorEnv(num_envs=2, level=9)
    with pytest.raises(TypeError, match="params"):
        UnicycleNavVectorEnv(num_envs=2, params="paper")
    with pytest.raises(ValueError, match="render_mode"):
        UnicycleNavVectorEnv(num_envs=2, render_mode="ascii")
    envs = UnicycleNavVectorEnv(num_envs=2)
    with pytest.raises(gym.error.ResetNeeded):
        envs.step(np.zeros((2, 2), np.float32))
    with pytest.raises(gym.error.ResetNeeded):
        envs.safety_batch()
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="first reset"):
        envs.reset(options={"reset_mask": np.array([True, False])})


class _Wobble(MotionModel):
    """A user-defined model (no batched kernel)."""

    def _reset(self) -> None:
        self._v = np.array([0.1, 0.0])

    def step(self, dt: float) -> None:
        self._p = self._p + self._v * dt


class _Turning(MotionModel):
    """A user-defined model whose velocity turns every step (a curving path, as benchmarks/curving.py's)."""

    def _reset(self) -> None:
        self._phase = 0.0
        self._v = np.array([0.6, 0.0])

    def step(self, dt: float) -> None:
        self._p = self._p + self._v * dt
        self._phase += 0.4 * dt
        self._v = 0.6 * np.array([np.cos(self._phase * 3.0), np.sin(self._phase * 3.0)])


def test_user_defined_motion_runs_on_the_python_path_as_single_envs() -> None:
    """World i with user-defined models (moved by its own set) equals the single env seeded s + i, resets included."""
    scene = Scenario(name="wobble", start=np.zeros(3), goal=np.array([3.0, 0.0, 0.0]),
                     obstacles=(Obstacle(0.3, _Wobble((1.5, 1.0))), Obstacle(0.35, _Turning((1.0, -0.8))),
                                Obstacle(0.3, Bouncing((2.0, 0.5), (0.4, -0.3), (0.5, 3.0, -1.5, 1.5), 0.3))),
                     arena=(-1.0, 4.0, -2.0, 2.0))
    seen = run_against_singles({"scenario": scene}, n=3, steps=120, max_steps=30)
    assert seen["autoreset"] >= 3
    turning = seen["velocities"][:, 0, 1]  # world 0's curving obstacle: its velocity changes step by step
    assert np.ptp(turning[:, 1]) > 0.5
    envs = UnicycleNavVectorEnv(num_envs=2, scenario=scene)
    envs.reset(seed=0)
    envs.step(np.ones((2, 2), np.float32))
    clone = pickle.loads(pickle.dumps(envs))
    np.testing.assert_array_equal(clone.step(np.zeros((2, 2), np.float32))[0],
                                  envs.step(np.zeros((2, 2), np.float32))[0])


def test_safety_batch_is_a_read_only_snapshot() -> None:
    envs = UnicycleNavVectorEnv(num_envs=2, level=2)
    envs.reset(seed=3)
    batch = envs.safety_batch()
    positions = batch.obstacle_positions.copy()
    envs.step(np.ones((2, 2), np.float32))
    np.testing.assert_array_equal(batch.obstacle_positions, positions)
    for name in BATCH_FIELDS:
        assert not getattr(batch, name).flags.writeable, name
    assert batch.n_envs == 2 and batch.n_obstacles.tolist() == [8, 8]
    state = envs.safety_state(1)
    np.testing.assert_array_equal(state.robot, envs.safety_batch().robot[1])


def test_open_scene_has_no_walls_and_empty_scene_works() -> None:
    envs = UnicycleNavVectorEnv(num_envs=2, start=(0, 0, 0), goal=(2, 0, 0))
    _, info = envs.reset(seed=0)
    batch = envs.safety_batch()
    assert batch.wall_mask.shape == (2, 0) and batch.obstacle_mask.shape == (2, 0)
    assert np.isinf(info["min_clearance"]).all()
    ref = singles(2, 300, start=(0, 0, 0), goal=(2, 0, 0))
    ref.reset(seed=0)
    for _ in range(12):
        a = np.array([[1.0, 0.0], [0.5, 1.0]], dtype=np.float32)
        out, want = envs.step(a), ref.step(a)
        np.testing.assert_allclose(out[0], want[0], atol=1e-6)
        np.testing.assert_array_equal(out[2], want[2])
        assert_info_equal(out[4], want[4])


def test_deepcopy_and_pickle_mid_episode() -> None:
    envs = UnicycleNavVectorEnv(num_envs=3, level=2, max_episode_steps=25)
    envs.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(10):
        envs.step(rng.uniform(-1, 1, (3, 2)).astype(np.float32))
    clones = [copy.deepcopy(envs), pickle.loads(pickle.dumps(envs))]
    for _ in range(30):
        a = rng.uniform(-1, 1, (3, 2)).astype(np.float32)
        want = envs.step(a)
        for clone in clones:
            got = clone.step(a)
            np.testing.assert_array_equal(got[0], want[0])
            np.testing.assert_array_equal(got[1], want[1])
            np.testing.assert_array_equal(got[2] | got[3], want[2] | want[3])


def test_render_draws_world_zero() -> None:
    envs = UnicycleNavVectorEnv(num_envs=2, level=1, render_mode="rgb_array")
    envs.reset(seed=0)
    envs.step(np.ones((2, 2), np.float32))
    frame = envs.render()
    single = UnicycleNavEnv(level=1, render_mode="rgb_array")
    single.reset(seed=0)
    single.step(np.ones(2, np.float32))
    np.testing.assert_array_equal(frame, single.render())
    envs.close()
    with pytest.warns(UserWarning, match="render_mode"):
        assert UnicycleNavVectorEnv(num_envs=1).render() is None


@pytest.mark.parametrize("turn", [40.0, 95.0, 150.0, 205.0, 260.0])
def test_near_contact_while_turning_takes_the_refined_sweep(turn: float, monkeypatch: pytest.MonkeyPatch) -> None:
    """Grazing an obstacle and a wall on a full-rate turn: contact is undecided on chords, the arc is refined."""
    import cbf_gym.envs.step_kernels as kernels

    refined = []
    original = kernels.refine_kernel
    monkeypatch.setattr(kernels, "refine_kernel", lambda *a, **k: refined.append(len(a[0])) or original(*a, **k))
    params = cbf_gym.Params()
    r, lookahead = params.robot.radius, params.robot.lookahead
    v, w = params.robot.v_max, params.robot.omega_max  # the normalised action (1, 1)
    rho = float(np.hypot(v / w, lookahead))  # the disc centre's circle about (0, v/ω)
    start_angle = np.arctan2(-v / w, lookahead)
    phi = start_angle + np.radians(turn)
    gap = 5e-4  # [m] true clearance at the closest point, well inside the chords' error
    centre = np.array([0.0, v / w]) + (rho + r + 0.3 + gap) * np.array([np.cos(phi), np.sin(phi)])
    x_max = rho + r + gap  # the circle's rightmost point grazes the wall too
    kwargs = {"start": (0.0, 0.0, 0.0), "goal": (0.0, 4.5, 0.0), "arena": (-4.0, x_max, -3.0, 5.0),
              "obstacles": [{"position": tuple(centre), "radius": 0.3}], "terminate_on_collision": False}
    envs = UnicycleNavVectorEnv(num_envs=2, **kwargs)
    ref = singles(2, 300, **kwargs)
    envs.reset(seed=0)
    ref.reset(seed=0)
    actions = np.array([[1.0, 1.0], [1.0, 0.97]], dtype=np.float32)
    for _ in range(45):
        got, want = envs.step(actions), ref.step(actions)
        assert_info_equal(got[4], want[4])
        np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-6)
        assert_batch_equal(envs.safety_batch(), SafetyBatch.stack([e.unwrapped.safety_state() for e in ref.envs]))
    assert refined, "the refinement path was not taken"


def test_motion_hint_rows_pad_and_grow() -> None:
    from cbf_gym.envs.vector_hints import MotionHintRows

    rows = MotionHintRows(3, 2)
    speeds, boxes, rebound = np.array([0.5, 1.0, 2.0]), np.arange(12.0).reshape(3, 4), np.array([1, 2, 0], np.int8)
    rows.set_rows(np.array([0, 2]), [1, 2], (speeds, boxes, rebound), m=3)  # grows to 3 obstacle rows
    assert rows.speeds.shape == (3, 3) and rows.boxes.shape == (3, 3, 4)
    np.testing.assert_array_equal(rows.speeds, [[0.5, np.nan, np.nan], [np.nan] * 3, [1.0, 2.0, np.nan]])
    np.testing.assert_array_equal(rows.boxes[2, :2], boxes[1:])
    assert np.isinf(rows.boxes[0, 1:]).all() and rows.rebound[2].tolist() == [2, 0, 0]
    rows.set_rows(np.array([1]), [3], (speeds, boxes, rebound), m=3)  # a full row: no padding
    np.testing.assert_array_equal(rows.speeds[1], speeds)
    assert not any(a.flags.writeable for a in rows.frozen_copies())


def test_engine_view_holds_the_batch_numbers_read_only_and_live() -> None:
    """The filter's hot path reads views, not the batch's copies: the same numbers, read-only, current after a step."""
    env = UnicycleNavVectorEnv(num_envs=3, level=2)
    with pytest.raises(gym.error.ResetNeeded):
        env.engine_view()
    env.reset(seed=5)
    for _ in range(2):
        view, batch = env.engine_view(), env.safety_batch()
        for name in ("robot", "obstacle_positions", "obstacle_velocities", "obstacle_radii", "obstacle_mask",
                     "wall_normals", "wall_offsets", "wall_mask", "obstacle_speeds", "obstacle_boxes",
                     "obstacle_rebound"):
            got, want = getattr(view, name), getattr(batch, name)
            np.testing.assert_array_equal(got, want, err_msg=name)
            assert got.dtype == want.dtype and not got.flags.writeable, name
        env.step(np.full((3, 2), 0.5, dtype=np.float32))
    np.testing.assert_array_equal(view.robot, env.safety_batch().robot)  # a view taken before: it moved along
    assert env.engine_view() is view  # cached while the arrays it views stay the same
    env._motion._grow(env._motion.m + 2, env._motion.p)  # what a reset to a scene with more obstacles does
    fresh = env.engine_view()
    assert fresh is not view and fresh.obstacle_positions.shape[1] == env._motion.m
    np.testing.assert_array_equal(fresh.obstacle_positions, env.safety_batch().obstacle_positions)
