"""The compiled step kernels (both envs) against the numpy oracle of the vector env, and the motion kernel's oracle."""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np
import pytest
import test_vector  # the same directory (pytest's default rootdir-less import)
from oracles.batched_motion import numpy_step
from oracles.vector_env import NumpyVectorEnv
from test_vector import ATOL, CASES, CUSTOM, assert_batch_equal, assert_info_equal, run_against_singles

from cbf_gym.envs import UnicycleNavEnv, UnicycleNavVectorEnv
from cbf_gym.world.batched_motion import BatchedMotion
from cbf_gym.world.obstacles import Bouncing, Obstacle, ObstacleSet, Segment, Waypoints

OPEN: dict[str, Any] = {**CUSTOM, "arena": None,
                        "obstacles": [o for o in CUSTOM["obstacles"] if not o.get("bounce")]}  # no walls


def lockstep(kwargs: dict[str, Any], n: int = 4, steps: int = 150, max_steps: int = 40, seed: int = 5) -> int:
    """Step the env and its numpy oracle with the same actions; compare everything; return the autoresets seen."""
    fast = UnicycleNavVectorEnv(num_envs=n, max_episode_steps=max_steps, **kwargs)
    ref = NumpyVectorEnv(num_envs=n, max_episode_steps=max_steps, **kwargs)
    obs, info = fast.reset(seed=seed)
    ref_obs, ref_info = ref.reset(seed=seed)
    np.testing.assert_allclose(obs, ref_obs, rtol=0, atol=1e-6)
    assert_info_equal(info, ref_info)
    rng = np.random.default_rng(seed)
    resets = 0
    for t in range(steps):
        actions = rng.uniform(-1.3, 1.3, (n, 2)).astype(np.float32)
        actions[rng.random(n) < 0.2] = 0.0  # straight-line and standing steps (the arc's small-turn limit)
        resets += int(fast.prev_done.sum())
        out, want = fast.step(actions), ref.step(actions)
        np.testing.assert_allclose(out[0], want[0], rtol=0, atol=1e-6, err_msg=f"obs at step {t}")
        np.testing.assert_allclose(out[1], want[1], rtol=0, atol=ATOL, err_msg=f"reward at step {t}")
        np.testing.assert_array_equal(out[2], want[2])
        np.testing.assert_array_equal(out[3], want[3])
        assert_info_equal(out[4], want[4])
        assert_batch_equal(fast.safety_batch(), ref.safety_batch())
        np.testing.assert_allclose(fast.pose, ref.pose, rtol=0, atol=ATOL)
    return resets


@pytest.mark.parametrize("case", sorted(CASES))
def test_kernels_equal_the_numpy_oracle(case: str) -> None:
    assert lockstep(CASES[case]) >= 2


def test_kernels_equal_the_numpy_oracle_in_an_open_scene_and_long_episodes() -> None:
    lockstep(OPEN, n=2, steps=120, max_steps=60)
    lockstep({**CUSTOM, "terminate_on_collision": False}, n=2, steps=240, max_steps=110)  # every event kind


def test_numpy_oracle_matches_single_envs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(test_vector, "UnicycleNavVectorEnv", NumpyVectorEnv)
    for case in ("custom", "level1"):
        seen = run_against_singles(CASES[case], atol=ATOL)  # the oracle agrees to rounding, not bit for bit
        assert seen["autoreset"] >= 2


def test_tied_clearances_show_the_lower_index_first() -> None:
    """Equal clearances (mirror-image obstacles) keep the scene order: a stable sort, as the oracle's, in both envs."""
    obstacles = [{"position": (3.0, -1.0), "radius": 0.3}, {"position": (3.0, 1.0), "radius": 0.3},
                 {"position": (1.5, 2.5), "radius": 0.3}, {"position": (1.5, -2.5), "radius": 0.3}]
    kwargs = {"start": (0.0, 0.0, 0.0), "goal": (6.0, 0.0, 0.0), "arena": None, "obstacles": obstacles}
    fast = UnicycleNavVectorEnv(num_envs=1, **kwargs)
    ref = NumpyVectorEnv(num_envs=1, **kwargs)
    obs, _ = fast.reset(seed=0)
    clearance = fast._clearance[0]
    assert clearance[0] == clearance[1] and clearance[2] == clearance[3] and clearance[2] < clearance[0]
    np.testing.assert_array_equal(obs, ref.reset(seed=0)[0])
    shown_y = obs[0, 12::6]  # each shown obstacle's y in the robot frame: order 2, 3, 0, 1
    np.testing.assert_allclose(shown_y, [2.5, -2.5, -1.0, 1.0], rtol=0, atol=1e-6)
    single = UnicycleNavEnv(**kwargs)
    np.testing.assert_array_equal(single.reset(seed=0)[0], obs[0])  # the same kernel, the same ties


def _motion_scenes() -> list[list[Obstacle]]:
    box = (-2.0, 2.0, -1.5, 1.5)
    return [
        [Obstacle(0.4, Bouncing((0.0, 0.0), (1.3, 0.7), box, 0.4)),
         Obstacle(0.5, Bouncing((1.0, -0.5), (0.5, -0.5), box, 0.5)),  # corners: both components at once
         Obstacle(0.3, Bouncing((0.3, 0.2), (0.0, 0.0), box, 0.3))],  # never moves, never due
        [Obstacle(0.3, Waypoints([(0, 0), (1.3, 0.2), (0.4, 1.1)], 0.7, loop=True, offset=0.35)),
         Obstacle(0.3, Waypoints([(0, 0), (2.0, 0.0), (2.0, 1.0)], 0.9, offset=2.55)),  # ping-pong, backwards
         Obstacle(0.3, Waypoints([(-1, 0), (1, 0)], 0.5, stop_at_end=True))],  # events on step ends exactly
        [Obstacle(0.4, Segment((3.5, 1.5), (0.3, 1.5), 0.5)),
         Obstacle(0.2, Waypoints([(0, 0), (0.05, 0.0), (0.05, 0.07)], 1.3, loop=True)),  # several events a step
         Obstacle(0.2, Waypoints([(0, 0), (0.3, 0.4)], 2.0, stop_at_end=True, offset=0.2)),
         Obstacle(0.2, Waypoints([(0, 0), (1.0, 0.0), (1.0, 5e-10), (1.0, 1.0)], 0.45, loop=True))],
        [],
    ]


def test_motion_kernel_equals_its_numpy_oracle() -> None:
    """Every event kind, also several per step and a waypoint within AT_EVENT of the last: the same state."""
    scenes, dt = _motion_scenes(), 0.1
    ref, fast = BatchedMotion(len(scenes), 1, dt), BatchedMotion(len(scenes), 1, dt)
    for i, scene in enumerate(scenes):
        ref.load(i, ObstacleSet(scene, dt=dt))
        fast.load(i, ObstacleSet(scene, dt=dt))
    due_steps = 0
    for _ in range(300):
        numpy_step(ref)
        due = fast.due.copy()
        fast.step()
        due_steps += bool((due <= fast.clock[:, None]).any())
        np.testing.assert_allclose(fast.z, ref.z, rtol=0, atol=1e-12)
        np.testing.assert_allclose(fast.vz, ref.vz, rtol=0, atol=1e-12)
        for name in ("pending", "seg", "sign", "stopped", "kind"):
            np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name), err_msg=name)
        np.testing.assert_allclose(fast.due, ref.due, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(fast.clock, ref.clock)
    assert due_steps > 100
    assert ref.stopped.any() and (ref.sign < 0).any()  # stops and reversals happened


def test_vector_env_survives_pickling_and_renders_world_0_as_the_single_env() -> None:
    envs = UnicycleNavVectorEnv(num_envs=2, level=1)
    envs.reset(seed=1)
    actions = np.full((2, 2), 0.5, dtype=np.float32)
    envs.step(actions)
    clone = pickle.loads(pickle.dumps(envs))
    np.testing.assert_array_equal(clone.step(actions)[0], envs.step(actions)[0])
