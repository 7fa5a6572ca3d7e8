"""The compiled sampled-motion rule (every face: ObstacleSet, single models, BatchedMotion) against the scalar oracle.

The oracle (``tests/oracles/sampled_motion.py``) is the rule as first written, one obstacle at a time in Python;
production runs only the kernels of ``cbf_gym.world.motion_compiled``.
"""

from __future__ import annotations

import numpy as np
import pytest
from oracles.sampled_motion import oracle_motion
from test_batched_motion import BOX, DT, _load, _scenes

from cbf_gym.params import RobotParams
from cbf_gym.world.obstacles import Bouncing, MotionModel, Obstacle, ObstacleSet, Waypoints
from cbf_gym.world.scene_random import random_scene, scene_config


class _Drift(MotionModel):
    """A user-defined model: a slow turn (no kernel; stepped by the set in Python)."""

    def _reset(self) -> None:
        self._v = np.array([0.3, 0.0])

    def step(self, dt: float) -> None:
        self._p = self._p + self._v * dt
        c, s = np.cos(0.2 * dt), np.sin(0.2 * dt)
        self._v = np.array([c * self._v[0] - s * self._v[1], s * self._v[0] + c * self._v[1]])


def _assert_same(z: np.ndarray, vz: np.ndarray, oracle) -> None:
    np.testing.assert_allclose(z, oracle.z, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vz, oracle.vz, rtol=0, atol=1e-12)


@pytest.mark.parametrize("k", range(5))
def test_obstacle_set_follows_the_oracle(k: int) -> None:
    scene = _scenes()[k]
    obstacles, oracle = ObstacleSet(scene, dt=DT), oracle_motion(scene, DT)
    for _ in range(400):
        _assert_same(obstacles.z, obstacles.vz, oracle)
        obstacles.step(DT)
        oracle.step(DT)
    assert obstacles.time == oracle.clock
    obstacles.reset()
    oracle.reset()
    _assert_same(obstacles.z, obstacles.vz, oracle)


def test_steps_of_changing_length_and_user_models_follow_the_oracle() -> None:
    scene = [*_scenes()[1], *_scenes()[2], Obstacle(0.3, _Drift((0.5, 0.5)))]
    obstacles, oracle = ObstacleSet(scene, dt=DT), oracle_motion(scene, DT)
    assert obstacles.has_user_models
    rng = np.random.default_rng(0)
    for _ in range(300):
        dt = float(rng.choice([0.1, 0.05, 0.13]))  # a new length re-plans the coming step first
        obstacles.step(dt)
        oracle.step(dt)
        _assert_same(obstacles.z, obstacles.vz, oracle)
        assert obstacles.dt == oracle.period


def test_single_models_and_random_scenes_follow_the_oracle() -> None:
    model = Bouncing((0.0, 0.0), (1.3, 0.7), BOX, 0.4)
    oracle = oracle_motion([Obstacle(0.4, model)], DT)
    path = Waypoints([(0, 0), (1.3, 0.2), (0.4, 1.1)], 0.7, loop=True, offset=0.35)
    path_oracle = oracle_motion([Obstacle(0.3, path)], DT)
    np.testing.assert_allclose(path.initial_position, [path_oracle.z[0].real, path_oracle.z[0].imag], atol=1e-15)
    for _ in range(200):
        model.step(DT)
        oracle.step(DT)
        path.step(DT)
        path_oracle.step(DT)
        np.testing.assert_allclose(model.position, [oracle.z[0].real, oracle.z[0].imag], rtol=0, atol=1e-12)
        np.testing.assert_allclose(path.velocity, [path_oracle.vz[0].real, path_oracle.vz[0].imag], atol=1e-12)
    rng = np.random.default_rng(3)
    from cbf_gym.world.scene_random import MOTIONS

    for motion in MOTIONS:  # every motion random scenes draw (static, crossing, bouncing, waypoint loops)
        config = scene_config(2, motion=motion) if motion != "static" else scene_config(0)
        scene = random_scene(rng, config, RobotParams()).obstacles
        obstacles, oracle = ObstacleSet(scene, dt=DT), oracle_motion(scene, DT)
        for _ in range(300):
            obstacles.step(DT)
            oracle.step(DT)
        _assert_same(obstacles.z, obstacles.vz, oracle)


def test_batched_worlds_follow_the_oracle() -> None:
    scenes = _scenes()
    motion, oracles = _load(scenes), [oracle_motion(scene, DT) for scene in scenes]
    for _ in range(300):
        motion.step()
        for o in oracles:
            o.step(DT)
    for i, o in enumerate(oracles):
        n = len(scenes[i])
        _assert_same(motion.z[i, :n], motion.vz[i, :n], o)
