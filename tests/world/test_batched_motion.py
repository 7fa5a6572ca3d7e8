"""BatchedMotion: N padded worlds of obstacles advance exactly as one ObstacleSet per world."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from cbf_gym.world.batched_motion import BatchedMotion
from cbf_gym.world.obstacles import (
    Bouncing,
    ConstantVelocity,
    MotionModel,
    Obstacle,
    ObstacleSet,
    Segment,
    Static,
    Waypoints,
)

DT = 0.1
BOX = (-2.0, 2.0, -1.5, 1.5)


def _scenes() -> list[list[Obstacle]]:
    """Worlds of different sizes covering every built-in model and mode (events on and off step ends)."""
    return [
        [Obstacle(0.3, Static((1.0, 1.0))), Obstacle(0.2, ConstantVelocity((0.0, 0.0), (0.3, -0.1)))],
        [Obstacle(0.4, Bouncing((0.0, 0.0), (1.3, 0.7), BOX, 0.4)),
         Obstacle(0.5, Bouncing((1.0, -0.5), (0.5, -0.5), BOX, 0.5)),  # corners: both components at once
         Obstacle(0.3, Bouncing((0.3, 0.2), (0.0, 0.0), BOX, 0.3))],  # never moves, never due
        [Obstacle(0.3, Waypoints([(0, 0), (1.3, 0.2), (0.4, 1.1)], 0.7, loop=True, offset=0.35)),
         Obstacle(0.3, Waypoints([(0, 0), (2.0, 0.0), (2.0, 1.0)], 0.9, offset=2.55)),  # ping-pong, backwards
         Obstacle(0.3, Waypoints([(-1, 0), (1, 0)], 0.5, stop_at_end=True))],  # events on step ends exactly
        [Obstacle(0.4, Segment((3.5, 1.5), (0.3, 1.5), 0.5)), Obstacle(0.4, Segment((5.0, 3.0), (0.3, 3.0), 0.45)),
         Obstacle(0.2, Waypoints([(0, 0), (0.05, 0.0), (0.05, 0.07)], 1.3, loop=True)),  # several events a step
         Obstacle(0.2, Waypoints([(0, 0), (0.3, 0.4)], 2.0, stop_at_end=True, offset=0.2)),
         Obstacle(0.25, Static((0.0, -1.0))),
         # a waypoint closer than AT_EVENT to the previous one: taken at once on arrival (the plan's inner loop)
         Obstacle(0.2, Waypoints([(0, 0), (1.0, 0.0), (1.0, 5e-10), (1.0, 1.0)], 0.45, loop=True))],
        [],  # no obstacles at all
    ]


def _load(scenes: list[list[Obstacle]], capacity: int = 1) -> BatchedMotion:
    motion = BatchedMotion(len(scenes), capacity, DT)
    for i, scene in enumerate(scenes):
        motion.load(i, ObstacleSet(scene, dt=DT))
    return motion


def _assert_rows_match(motion: BatchedMotion, sets: list[ObstacleSet]) -> None:
    for i, s in enumerate(sets):
        n = len(s)
        np.testing.assert_allclose(motion.z[i, :n], s.z, rtol=0, atol=1e-12)
        np.testing.assert_allclose(motion.vz[i, :n], s.vz, rtol=0, atol=1e-12)
        assert motion.mask[i, :n].all() and not motion.mask[i, n:].any()
        assert (motion.z[i, n:] == 0).all() and (motion.vz[i, n:] == 0).all()  # padding stays zero


def test_every_model_matches_its_obstacle_set_over_many_steps() -> None:
    scenes = _scenes()
    motion = _load(scenes)  # capacity 1: load grows the arrays
    assert motion.m == 6
    sets = [ObstacleSet(scene, dt=DT) for scene in scenes]
    for _ in range(400):
        _assert_rows_match(motion, sets)
        motion.step()
        for s in sets:
            s.step(DT)
    _assert_rows_match(motion, sets)
    np.testing.assert_allclose(motion.clock, [s.time for s in sets], rtol=0, atol=0)


def test_events_really_happen_and_paths_are_kept() -> None:
    motion = _load(_scenes())
    vx = []
    for _ in range(200):
        motion.step()
        vx.append(motion.vz[1, 0].real)
    assert np.any(np.diff(np.sign(vx)) != 0)  # the bouncing disc reflected
    assert motion.z[3, 0] == pytest.approx(0.3 + 1.5j, abs=1e-12)  # the segment ended on its end point
    assert motion.vz[3, 0] == 0 and motion.vz[2, 2] == 0  # and stopped
    lo = np.array([BOX[0], BOX[2]]) + 0.4
    hi = np.array([BOX[1], BOX[3]]) - 0.4
    z = motion.z[1, 0]
    assert lo[0] - 1e-12 <= z.real <= hi[0] + 1e-12 and lo[1] - 1e-12 <= z.imag <= hi[1] + 1e-12


def test_reload_and_copy_rows_restart_a_world() -> None:
    scenes = _scenes()
    motion = _load(scenes)
    for _ in range(37):
        motion.step()
    fresh = _load(scenes)
    motion.load(2, ObstacleSet(scenes[2], dt=DT))
    template = _load([scenes[3]])
    motion.copy_rows(np.array([0, 4]), template, 0)
    assert motion.clock[[0, 2, 4]].tolist() == [0.0, 0.0, 0.0]
    for _ in range(60):
        motion.step()
        fresh.step()
        template.step()
    np.testing.assert_array_equal(motion.z[2], fresh.z[2])
    np.testing.assert_array_equal(motion.z[0], template.z[0])
    np.testing.assert_array_equal(motion.z[4], template.z[0])
    untouched = ObstacleSet(scenes[1], dt=DT)  # world 1 was never reset: 97 steps in
    for _ in range(97):
        untouched.step(DT)
    np.testing.assert_allclose(motion.z[1, :3], untouched.z, rtol=0, atol=1e-12)


def test_copies_and_pickles_step_identically() -> None:
    motion = _load(_scenes())
    for _ in range(11):
        motion.step()
    clones = [copy.deepcopy(motion), pickle.loads(pickle.dumps(motion))]
    for _ in range(120):
        motion.step()
        for c in clones:
            c.step()
    for c in clones:
        np.testing.assert_array_equal(c.z, motion.z)
        np.testing.assert_array_equal(c.vz, motion.vz)


class _Custom(MotionModel):
    def _reset(self) -> None:
        self._v = np.zeros(2)

    def step(self, dt: float) -> None:
        pass


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="n_envs"):
        BatchedMotion(0, 1, DT)
    with pytest.raises(ValueError, match="dt"):
        BatchedMotion(1, 1, 0.0)
    motion = BatchedMotion(1, 1, DT)
    with pytest.raises(TypeError, match="compiled kernel"):
        motion.load(0, ObstacleSet([Obstacle(0.3, _Custom((0.0, 0.0)))], dt=DT))
    with pytest.raises(ValueError, match=r"dt=0\.1"):
        motion.load(0, ObstacleSet([Obstacle(0.3, Static((0.0, 0.0)))], dt=0.05))
    stepped = ObstacleSet([Obstacle(0.3, Static((0.0, 0.0)))], dt=DT)
    stepped.step(DT)
    with pytest.raises(ValueError, match="freshly reset"):
        motion.load(0, stepped)
    before = motion.z.copy(), motion.mask.copy()
    with pytest.raises(ValueError, match=r"dt=0\.1"):
        motion.load_external(0, ObstacleSet([Obstacle(0.3, _Custom((0.0, 0.0)))], dt=0.05))
    with pytest.raises(ValueError, match="freshly reset"):
        motion.load_external(0, stepped)
    np.testing.assert_array_equal(motion.z, before[0])  # a refused load changes nothing
    np.testing.assert_array_equal(motion.mask, before[1])


def test_external_rows_take_the_sets_state_and_grow_the_rows() -> None:
    custom = ObstacleSet([Obstacle(0.3, _Custom((1.0, 2.0))), Obstacle(0.4, Static((-1.0, 0.5)))], dt=DT)
    motion = BatchedMotion(2, 1, DT)
    motion.load_external(1, custom)
    assert motion.m == 2
    np.testing.assert_array_equal(motion.z[1], [1.0 + 2.0j, -1.0 + 0.5j])
    np.testing.assert_array_equal(motion.radii[1], [0.3, 0.4])
    assert motion.mask.tolist() == [[False, False], [True, True]]
    assert (motion.kind == 0).all() and np.isinf(motion.due).all()  # passive: the kernel never plans them


def test_loading_many_worlds_through_one_set_equals_loading_each() -> None:
    scenes = _scenes()
    one_by_one = _load(scenes)
    together = BatchedMotion(len(scenes), 1, DT)
    together.load_scenes(np.arange(len(scenes)), scenes)
    for _ in range(150):
        for name in ("z", "vz", "radii", "mask", "due", "pending", "kind", "seg", "sign", "stopped"):
            np.testing.assert_array_equal(getattr(together, name), getattr(one_by_one, name), err_msg=name)
        together.step()
        one_by_one.step()
    with pytest.raises(TypeError, match="compiled kernel"):
        together.load_scenes(np.array([1]), [[Obstacle(0.3, _Custom((0.0, 0.0)))]])
