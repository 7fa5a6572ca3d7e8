"""Obstacle motion models and the vectorised ObstacleSet."""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cbf_gym.obstacles import (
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


def reference_waypoint(pts: np.ndarray, speed: float, mode: str, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Straightforward scalar reference: position and velocity after arc length ``s``."""
    if mode == "loop":
        pts = np.vstack([pts, pts[:1]])
    seg = np.diff(pts, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate(([0.0], np.cumsum(lengths)))
    total = cum[-1]
    sign = 1.0
    if mode == "stop":
        d = min(s, total)
    elif mode == "loop":
        d = s % total
    else:
        period = s % (2 * total)
        d, sign = (period, 1.0) if period <= total else (2 * total - period, -1.0)
    k = int(np.clip(np.searchsorted(cum, d, side="right") - 1, 0, len(seg) - 1))
    pos = pts[k] + (d - cum[k]) / lengths[k] * seg[k]
    kv = int(np.clip(np.searchsorted(cum, d + 1e-9 * sign, side="right") - 1, 0, len(seg) - 1))
    vel = sign * speed * seg[kv] / lengths[kv]
    if mode == "stop" and s >= total:
        vel = np.zeros(2)
    return pos, vel


def reference_bounce(p: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray, dt: float):
    span = hi - lo
    raw = p - lo + v * dt
    period = np.mod(raw, 2 * span)
    reflected = period > span
    return lo + np.where(reflected, 2 * span - period, period), np.where(reflected, -v, v)


def test_static_and_constant_velocity() -> None:
    s = Static((1.0, 2.0))
    s.step(DT)
    assert s.position.tolist() == [1.0, 2.0] and s.velocity.tolist() == [0.0, 0.0]
    c = ConstantVelocity((0.0, 0.0), (1.0, -2.0))
    for _ in range(10):
        c.step(DT)
    np.testing.assert_allclose(c.position, [1.0, -2.0], atol=1e-12)
    c.reset()
    assert c.position.tolist() == [0.0, 0.0]
    assert c.max_speed == pytest.approx(math.sqrt(5.0))


def test_segment_reaches_end_and_stops() -> None:
    seg = Segment((3.5, 1.5), (0.3, 1.5), 0.5)
    np.testing.assert_allclose(seg.velocity, [-0.5, 0.0])
    for _ in range(100):  # 10 s > 3.2 m / 0.5 m/s
        seg.step(DT)
    np.testing.assert_allclose(seg.position, [0.3, 1.5], atol=1e-12)
    assert seg.velocity.tolist() == [0.0, 0.0]


@pytest.mark.parametrize("mode", ["loop", "pingpong", "stop"])
def test_waypoints_match_reference(mode: str) -> None:
    pts = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.5, 2.0]])
    model = Waypoints(pts, 0.7, loop=mode == "loop", stop_at_end=mode == "stop")
    for k in range(1, 200):
        model.step(DT)
        pos, vel = reference_waypoint(pts, 0.7, mode, 0.7 * DT * k)
        np.testing.assert_allclose(model.position, pos, atol=1e-9)
        np.testing.assert_allclose(model.velocity, vel, atol=1e-9)


def test_waypoint_offset_starts_part_way() -> None:
    w = Waypoints([(0.0, 0.0), (2.0, 0.0)], 1.0, offset=3.0)  # ping-pong: 2 m out, then 1 m back
    np.testing.assert_allclose(w.initial_position, [1.0, 0.0])
    np.testing.assert_allclose(w.velocity, [-1.0, 0.0])
    w.step(1.0)
    np.testing.assert_allclose(w.position, [0.0, 0.0], atol=1e-12)
    w.reset()
    np.testing.assert_allclose(w.position, [1.0, 0.0])


def test_bouncing_stays_inside_and_keeps_speed() -> None:
    b = Bouncing((0.0, 0.0), (3.0, -2.2), (-1.0, 1.0, -1.0, 1.0), 0.3)
    for _ in range(500):
        b.step(DT)
        assert np.all(np.abs(b.position) <= 0.7 + 1e-9)
        assert np.hypot(*b.velocity) == pytest.approx(np.hypot(3.0, 2.2))


def test_bouncing_many_reflections_in_one_step() -> None:
    b = Bouncing((0.0, 0.0), (25.0, 0.0), (-1.0, 1.0, -1.0, 1.0), 0.5)
    b.step(0.1)  # 2.5 m in a 1 m wide box: out to 0.5, back to -0.5, out again to 0.5
    np.testing.assert_allclose(b.position, [0.5, 0.0], atol=1e-12)


@pytest.mark.parametrize("kwargs, match", [
    ({"waypoints": [(0, 0)], "speed": 1.0}, "shape"),
    ({"waypoints": [(0, 0), (0, 0)], "speed": 1.0}, "differ"),
    ({"waypoints": [(0, 0), (1, np.nan)], "speed": 1.0}, "finite"),
    ({"waypoints": [(0, 0), (1, 0)], "speed": 0.0}, "speed"),
    ({"waypoints": [(0, 0), (1, 0)], "speed": 1.0, "offset": -1.0}, "offset"),
])
def test_waypoint_validation(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Waypoints(**kwargs)


def test_other_validation() -> None:
    with pytest.raises(ValueError, match="outside"):
        Bouncing((5.0, 0.0), (1.0, 0.0), (-1.0, 1.0, -1.0, 1.0), 0.3)
    with pytest.raises(ValueError, match="radius"):
        Bouncing((0.0, 0.0), (1.0, 0.0), (-1.0, 1.0, -1.0, 1.0), -0.3)
    with pytest.raises(ValueError, match="radius"):
        Obstacle(-0.1, Static((0.0, 0.0)))
    with pytest.raises(TypeError, match="motion"):
        Obstacle(0.1, (0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="position"):
        Static((np.nan, 0.0))


def _mixed_models() -> list[MotionModel]:
    box = (-3.0, 3.0, -3.0, 3.0)
    return [
        Bouncing((0.0, 0.0), (1.3, 0.4), box, 0.4),
        Static((1.0, 1.0)),
        Waypoints([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)], 0.6, loop=True),
        Bouncing((1.0, -1.0), (-0.2, 2.0), box, 0.2),  # interleaved with the first: index-array kernel
        Segment((3.0, 0.0), (0.0, 0.0), 0.5),
        ConstantVelocity((0.0, 2.0), (0.1, -0.1)),
        Waypoints([(0.0, 0.0), (2.0, 0.0)], 1.1, offset=0.5),
    ]


def test_set_matches_individual_models() -> None:
    models = _mixed_models()
    obstacles = [Obstacle(0.3, m) for m in models]
    solo = [m.copy() for m in models]
    world = ObstacleSet(obstacles)
    for _ in range(300):
        world.step(DT)
        for m in solo:
            m.step(DT)
        np.testing.assert_allclose(world.positions, [m.position for m in solo], atol=1e-12)
        np.testing.assert_allclose(world.velocities, [m.velocity for m in solo], atol=1e-12)
    # The set never advances its templates.
    for template, fresh in zip(models, _mixed_models(), strict=True):
        np.testing.assert_array_equal(template.position, fresh.position)


def test_set_reset_views_and_copies() -> None:
    world = ObstacleSet([Obstacle(0.3, m) for m in _mixed_models()])
    start = world.positions
    for _ in range(17):
        world.step(DT)
    moved = world.positions
    assert not np.array_equal(start, moved)
    moved[:] = 0.0  # a copy: the set is unaffected
    assert not np.array_equal(world.positions, moved)
    with pytest.raises(ValueError):
        world.z[0] = 0.0  # the live view is read-only
    world.reset()
    np.testing.assert_array_equal(world.positions, start)
    assert world.radii.flags.writeable is False and len(world) == 7
    assert world.max_speed == pytest.approx(math.hypot(-0.2, 2.0))


def test_set_event_schedule_matches_exact_path() -> None:
    """Between corners the set moves obstacles by z += v·dt; positions stay on the exact path."""
    pts = np.array([[0.0, 0.0], [1.5, 0.2], [1.0, 2.0]])
    world = ObstacleSet([Obstacle(0.3, Waypoints(pts, 0.37, loop=True))])
    for k in range(1, 1000):
        world.step(DT)
        pos, vel = reference_waypoint(pts, 0.37, "loop", 0.37 * DT * k)
        np.testing.assert_allclose(world.positions[0], pos, atol=1e-9)
        np.testing.assert_allclose(world.velocities[0], vel, atol=1e-9)


class Circle(MotionModel):
    """A user-defined model (not vectorised): uniform circular motion."""

    def __init__(self, centre: tuple[float, float], radius: float, rate: float) -> None:
        super().__init__((centre[0] + radius, centre[1]))
        self.centre, self.radius, self.rate, self.t = np.array(centre), radius, rate, 0.0
        self._reset()

    def _reset(self) -> None:
        self.t = 0.0
        self._v = np.array([0.0, self.radius * self.rate])

    def step(self, dt: float) -> None:
        self.t += dt
        a = self.rate * self.t
        self._p = self.centre + self.radius * np.array([math.cos(a), math.sin(a)])
        self._v = self.radius * self.rate * np.array([-math.sin(a), math.cos(a)])


def test_user_defined_model_in_a_set() -> None:
    template = Circle((0.0, 0.0), 1.0, 0.5)
    world = ObstacleSet([Obstacle(0.2, template), Obstacle(0.2, Static((5.0, 5.0)))])
    for _ in range(10):
        world.step(DT)
    np.testing.assert_allclose(world.positions[0], [math.cos(0.5), math.sin(0.5)], atol=1e-12)
    assert template.t == 0.0  # stepped through a private copy
    assert world.max_speed == math.inf


def test_models_and_sets_pickle_and_copy() -> None:
    world = ObstacleSet([Obstacle(0.3, m) for m in _mixed_models()])
    for _ in range(5):
        world.step(DT)
    for clone in (pickle.loads(pickle.dumps(world)), copy.deepcopy(world)):
        for _ in range(50):
            clone.step(DT)
        ref = copy.deepcopy(world)
        for _ in range(50):
            ref.step(DT)
        np.testing.assert_array_equal(clone.positions, ref.positions)


@settings(max_examples=40, deadline=None)
@given(
    pts=st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=2, max_size=5),
    speed=st.floats(0.05, 3.0),
    mode=st.sampled_from(["loop", "pingpong", "stop"]),
)
def test_waypoints_property(pts: list[tuple[float, float]], speed: float, mode: str) -> None:
    arr = np.array(pts)
    closed = np.vstack([arr, arr[:1]]) if mode == "loop" else arr
    if np.any(np.hypot(*np.diff(closed, axis=0).T) < 1e-3):
        return
    world = ObstacleSet([Obstacle(0.3, Waypoints(arr, speed, loop=mode == "loop", stop_at_end=mode == "stop"))])
    for k in range(1, 120):
        world.step(DT)
        pos, _ = reference_waypoint(arr, speed, mode, speed * DT * k)
        np.testing.assert_allclose(world.positions[0], pos, atol=1e-8)


@settings(max_examples=40, deadline=None)
@given(
    p=st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6)),
    v=st.tuples(st.floats(-4, 4), st.floats(-4, 4)),
)
def test_bouncing_property(p: tuple[float, float], v: tuple[float, float]) -> None:
    lo, hi = np.array([-0.7, -0.7]), np.array([0.7, 0.7])
    world = ObstacleSet([Obstacle(0.3, Bouncing(p, v, (-1.0, 1.0, -1.0, 1.0), 0.3))])
    rp, rv = np.array(p, dtype=float), np.array(v, dtype=float)
    for _ in range(100):
        world.step(DT)
        rp, rv = reference_bounce(rp, rv, lo, hi, DT)
        np.testing.assert_allclose(world.positions[0], rp, atol=1e-9)
        assert np.all(world.positions[0] >= lo - 1e-9) and np.all(world.positions[0] <= hi + 1e-9)
