"""The vector env's reset path from raw scene draws equals the model-object path, value for value."""

from __future__ import annotations

import numpy as np
import pytest

from cbf_gym.control.predict import motion_hints
from cbf_gym.envs.vector_hints import draw_hints
from cbf_gym.params import RobotParams
from cbf_gym.world.batched_motion import BatchedMotion
from cbf_gym.world.motion_rows import STATE as _STATE
from cbf_gym.world.scene_random import MOTIONS, draw_scene, random_scene, scene_config

ROBOT = RobotParams()


def _configs() -> list[tuple[int, str | None]]:
    return [(level, motion) for level in (0, 1, 2) for motion in (None, *MOTIONS)]


@pytest.mark.parametrize(("level", "motion"), _configs())
def test_draws_build_the_random_scene(level: int, motion: str | None) -> None:
    cfg = scene_config(level, motion=motion, max_speed=0.5 if motion not in (None, "static") and level == 0 else None)
    for seed in range(5):
        draw = draw_scene(np.random.default_rng(seed), cfg, ROBOT)
        scene = random_scene(np.random.default_rng(seed), cfg, ROBOT)
        built = draw.scenario()
        assert np.array_equal(built.start, scene.start) and np.array_equal(built.goal, scene.goal)
        assert built.arena == scene.arena
        assert [o.radius for o in built.obstacles] == [o.radius for o in scene.obstacles]
        assert [type(o.motion) for o in built.obstacles] == [type(o.motion) for o in scene.obstacles]
        for a, b in zip(built.obstacles, scene.obstacles, strict=True):
            assert np.array_equal(a.motion.initial_position, b.motion.initial_position)


@pytest.mark.parametrize(("level", "motion"), _configs())
def test_load_draws_equals_load_scenes_and_hints_equal_motion_hints(level: int, motion: str | None) -> None:
    cfg = scene_config(level, motion=motion, max_speed=0.5 if motion not in (None, "static") and level == 0 else None)
    draws = [draw_scene(np.random.default_rng(seed), cfg, ROBOT) for seed in range(6)]
    rows = np.array([0, 2, 3, 5, 6, 7])
    fast, slow = BatchedMotion(8, 2, 0.1), BatchedMotion(8, 2, 0.1)
    fast.load_draws(rows, draws)
    slow.load_scenes(rows, [d.scenario().obstacles for d in draws])
    for _ in range(40):  # the loaded states, then every event the first 4 s bring, agree exactly
        for name in _STATE:
            assert np.array_equal(getattr(fast, name), getattr(slow, name)), name
        fast.step()
        slow.step()
    expected = motion_hints([o for d in draws for o in d.scenario().obstacles])
    for got, want in zip(draw_hints(draws), expected, strict=True):
        assert got.dtype == want.dtype
        np.testing.assert_array_equal(got, want)


def test_uniform_is_numpys_uniform_bit_for_bit() -> None:
    # the scene draws rely on it: a numpy that changed its scalar uniform would change every scene
    from cbf_gym.world.scene_random import _uniform

    spans = [(-np.pi, np.pi), (-np.pi / 4, np.pi / 4), (0.25, 0.75), (0.2, 0.4), (0.0, 7.3), (-3.25, 3.25), (1.5, 1.5)]
    for seed in range(3):
        ours, theirs = np.random.default_rng(seed), np.random.default_rng(seed)
        for _ in range(300):
            for lo, hi in spans:
                got, want = _uniform(ours, lo, hi), theirs.uniform(lo, hi)
                assert got == want and type(got) is type(want)
        assert ours.bit_generator.state == theirs.bit_generator.state
    with pytest.raises(ValueError):
        np.random.default_rng(0).uniform(1.0, 0.0)
    with pytest.raises(ValueError):
        _uniform(np.random.default_rng(0), 1.0, 0.0)
