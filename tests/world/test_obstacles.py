"""Obstacle motion models and the vectorised ObstacleSet."""

from __future__ import annotations

import copy
import math
import pickle

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from cbf_gym.world.motion_compiled import AT_EVENT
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


def _legs(pts: np.ndarray, mode: str) -> tuple[list[tuple[np.ndarray, np.ndarray]], bool]:
    """The path as a list of straight legs (a, b) for one period, and whether it repeats."""
    if mode == "loop":
        pts = np.vstack([pts, pts[:1]])
    forward = [(pts[k], pts[k + 1]) for k in range(len(pts) - 1)]
    if mode == "pingpong":
        return forward + [(b, a) for a, b in reversed(forward)], True
    return forward, mode == "loop"


class SampledWaypoints:
    """Straightforward scalar reference of sampled waypoint motion, written leg by leg.

    Each step the obstacle moves ``speed·dt`` along its leg, unless the leg's end is at most that far
    (+1e-9 m): then it lands on the leg's end and continues on the next leg (or stops) next step.
    """

    def __init__(self, pts: np.ndarray, speed: float, mode: str, offset: float = 0.0) -> None:
        self.legs, self.repeat = _legs(np.asarray(pts, dtype=float), mode)
        self.speed, self.leg, self.stopped = speed, 0, False
        lengths = [float(np.hypot(*(b - a))) for a, b in self.legs]
        s = offset
        if self.repeat:
            s %= sum(lengths)
        while s >= lengths[self.leg]:  # at a waypoint: the leg it leaves along
            s -= lengths[self.leg]
            if not self._next_leg():
                break
        a, b = self.legs[self.leg]
        self.p = b.copy() if self.stopped else a + s / lengths[self.leg] * (b - a)
        self._plan()

    def _next_leg(self) -> bool:
        if self.leg + 1 < len(self.legs):
            self.leg += 1
        elif self.repeat:
            self.leg = 0
        else:
            self.stopped = True
        return not self.stopped

    def _plan(self) -> None:
        # standing on the leg's end already (within the kernels' AT_EVENT, 1e-9 m): take it now, as the model does
        while not self.stopped and float(np.hypot(*(self.legs[self.leg][1] - self.p))) <= 1e-9:
            self.p = self.legs[self.leg][1].copy()
            self._next_leg()
        if self.stopped:
            self.v, self.lands = np.zeros(2), False
            return
        a, b = self.legs[self.leg]
        left = float(np.hypot(*(b - self.p)))
        self.lands = left <= self.speed * DT_REF + 1e-9
        self.v = (b - self.p) / DT_REF if self.lands else self.speed * (b - a) / np.hypot(*(b - a))

    def step(self) -> None:
        if self.lands:
            self.p = self.legs[self.leg][1].copy()
            self._next_leg()
        else:
            self.p = self.p + self.v * DT_REF
        self._plan()


DT_REF = DT


def sampled_bounce(p: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                   dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One sampled step of a bouncing centre: (end position, velocity held, nominal velocity after)."""
    # On a wall (within the model's AT_EVENT tolerance) and moving out: reflect at once.
    v = np.where(((v > 0) & (p >= hi - AT_EVENT)) | ((v < 0) & (p <= lo + AT_EVENT)), -v, v)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t_wall = np.where(v > 0, (hi - p) / v, np.where(v < 0, (lo - p) / v, np.inf))
    t, speed = t_wall.min(), np.hypot(*v)
    if t == np.inf or t * speed > speed * dt + 1e-9:
        return p + v * dt, v, v
    end = np.clip(p + v * t, lo, hi)
    hit = t_wall <= t + 1e-9
    end = np.where(hit, np.where(v > 0, hi, lo), end)
    return end, (end - p) / dt, np.where(hit, -v, v)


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
    assert seg.position.tolist() == [0.3, 1.5]  # exactly on the end point
    assert seg.velocity.tolist() == [0.0, 0.0]


def test_paper_segments_take_whole_steps() -> None:
    """3.2 m at 0.5 m/s is 64 steps of 0.1 s: full speed until the end, no partial step."""
    seg = Segment((3.5, 1.5), (0.3, 1.5), 0.5)
    for k in range(64):
        np.testing.assert_allclose(seg.velocity, [-0.5, 0.0], atol=1e-12)
        seg.step(DT)
        if k < 63:
            assert seg.position[0] > 0.3 + 0.04
    assert seg.position.tolist() == [0.3, 1.5] and seg.velocity.tolist() == [0.0, 0.0]


def test_segment_shortens_its_last_step_to_stop_on_the_end() -> None:
    end = (1.0, 0.3)
    seg = Segment((0.0, 0.0), end, 0.37)
    length = math.hypot(*end)
    whole = math.floor(length / (0.37 * DT))  # full steps; one shortened step follows
    for _ in range(whole):
        assert np.hypot(*seg.velocity) == pytest.approx(0.37, abs=1e-12)
        seg.step(DT)
    left = length - whole * 0.37 * DT
    assert 0 < left < 0.37 * DT
    assert np.hypot(*seg.velocity) == pytest.approx(left / DT, abs=1e-9)  # same direction, slower
    np.testing.assert_allclose(seg.velocity / np.hypot(*seg.velocity), np.array(end) / length, atol=1e-12)
    seg.step(DT)
    assert seg.position.tolist() == list(end) and seg.velocity.tolist() == [0.0, 0.0]
    seg.step(DT)
    assert seg.position.tolist() == list(end)


@pytest.mark.parametrize("mode", ["loop", "pingpong", "stop"])
def test_waypoints_match_reference(mode: str) -> None:
    pts = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.5, 2.0]])
    model = Waypoints(pts, 0.7, loop=mode == "loop", stop_at_end=mode == "stop")
    ref = SampledWaypoints(pts, 0.7, mode)
    for _ in range(300):
        np.testing.assert_allclose(model.velocity, ref.v, atol=1e-9)
        model.step(DT)
        ref.step()
        np.testing.assert_allclose(model.position, ref.p, atol=1e-9)


@pytest.mark.parametrize("mode", ["loop", "pingpong", "stop"])
def test_waypoint_corners_land_exactly_at_a_step_end(mode: str) -> None:
    """2.05 m at 0.7 m/s is no whole number of steps: the step reaching a corner ends on it."""
    pts = np.array([[0.0, 0.0], [2.05, 0.0], [2.05, 1.1], [0.5, 2.0]])
    model = Waypoints(pts, 0.7, loop=mode == "loop", stop_at_end=mode == "stop")
    corners = 0
    for _ in range(300):
        v0, p0 = model.velocity, model.position
        model.step(DT)
        v1 = model.velocity
        turned = not np.allclose(v0 / max(np.hypot(*v0), 1e-300), v1 / max(np.hypot(*v1), 1e-300), atol=1e-9)
        if turned:  # a corner, reversal or stop: exactly on a waypoint
            corners += 1
            assert any(model.position.tolist() == q.tolist() for q in pts), (p0, model.position)
        if np.hypot(*v0) < 0.7 - 1e-9 and np.hypot(*v0) > 0:  # a shortened step always ends on a waypoint
            assert any(model.position.tolist() == q.tolist() for q in pts)
    assert corners >= (3 if mode == "stop" else 10)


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
    speed, bounces = np.hypot(3.0, 2.2), 0
    for _ in range(500):
        v0 = b.velocity
        b.step(DT)
        assert np.all(b.position >= -1.0 + 0.3) and np.all(b.position <= 1.0 - 0.3)  # exactly, no tolerance
        held = np.hypot(*v0)
        assert held <= speed + 1e-12
        if held < speed - 1e-9:  # a shortened step ends with the disc on a wall
            bounces += 1
            assert 1.0 - 0.3 in b.position.tolist() or -1.0 + 0.3 in b.position.tolist()
    assert bounces > 50


def test_bouncing_one_reflection_per_step() -> None:
    """25 m/s in a 1 m wide box: every step ends on a wall and reverses (one bounce per step)."""
    b = Bouncing((0.0, 0.0), (25.0, 0.0), (-1.0, 1.0, -1.0, 1.0), 0.5)
    np.testing.assert_allclose(b.velocity, [5.0, 0.0])  # 0.5 m to the wall in 0.1 s
    b.step(0.1)
    assert b.position.tolist() == [0.5, 0.0] and b.velocity.tolist() == [-10.0, 0.0]  # 1 m across
    b.step(0.1)
    assert b.position.tolist() == [-0.5, 0.0] and b.velocity.tolist() == [10.0, 0.0]


def test_bouncing_corner_reflects_both_components() -> None:
    b = Bouncing((0.0, 0.0), (1.0, 1.0), (-1.0, 1.0, -1.0, 1.0), 0.5)
    for _ in range(5):
        b.step(DT)
    assert b.position.tolist() == [0.5, 0.5]
    np.testing.assert_allclose(b.velocity, [-1.0, -1.0], atol=1e-12)


def test_bouncing_starting_on_a_wall_reflects_at_once() -> None:
    b = Bouncing((0.7, 0.0), (1.0, 0.5), (-1.0, 1.0, -1.0, 1.0), 0.3)
    np.testing.assert_allclose(b.velocity, [-1.0, 0.5])  # no zero-length step against the wall
    b.step(DT)
    np.testing.assert_allclose(b.position, [0.6, 0.05], atol=1e-15)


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


def test_set_event_schedule_matches_sampled_path() -> None:
    """Between corners the set moves obstacles by z += v·dt alone; positions stay on the sampled path."""
    pts = np.array([[0.0, 0.0], [1.5, 0.2], [1.0, 2.0]])
    world = ObstacleSet([Obstacle(0.3, Waypoints(pts, 0.37, loop=True))])
    ref = SampledWaypoints(pts, 0.37, "loop")
    for _ in range(1000):
        np.testing.assert_allclose(world.velocities[0], ref.v, atol=1e-9)
        world.step(DT)
        ref.step()
        np.testing.assert_allclose(world.positions[0], ref.p, atol=1e-9)


def _event_heavy_models() -> list[MotionModel]:
    """Every kind, with fast and awkward cases: several events per second, none on a step boundary."""
    box = (-1.0, 1.3, -0.9, 1.0)
    return [
        *_mixed_models(),
        Bouncing((0.0, 0.0), (7.3, -4.1), box, 0.3),
        Bouncing((0.2, 0.0), (0.0, 3.3), box, 0.25),
        Bouncing((0.7, 0.3), (1.0, -0.4), box, 0.6),  # starts on the wall, moving out
        Waypoints([(0.0, 0.0), (0.13, 0.0), (0.13, 0.21)], 2.9, loop=True),  # corners every step or so
        Waypoints([(0.0, 0.0), (0.37, 0.1), (0.2, 0.5)], 1.7),
        Waypoints([(0.0, 0.0), (0.37, 0.1), (0.2, 0.5)], 0.9, stop_at_end=True, offset=0.2),
        Segment((1.0, 1.0), (1.13, 0.97), 0.7),
        Static((0.0, 0.0)),
    ]


@pytest.mark.parametrize("dt", [DT, 0.037, 0.25])
def test_motion_is_linear_at_the_reported_velocity_within_every_step(dt: float) -> None:
    """Sampled motion: each step moves every obstacle by exactly (reported velocity)·dt."""
    models = _event_heavy_models()
    world = ObstacleSet([Obstacle(0.2, m) for m in models], dt=dt)
    solo = [m.copy() for m in models]
    for m in solo:
        m.step(dt)  # the first step sets a single model's period ...
        m.reset()  # ... which a reset returns to 0.1 s: re-planned at the next step
    for _ in range(400):
        p0, v0 = world.positions, world.velocities
        world.step(dt)
        np.testing.assert_allclose(world.positions - p0, v0 * dt, rtol=0, atol=1e-12)
        for m in solo:
            m.step(dt)
        np.testing.assert_allclose(world.positions, [m.position for m in solo], rtol=0, atol=1e-12)
        np.testing.assert_allclose(world.velocities, [m.velocity for m in solo], rtol=0, atol=1e-12)
    assert world.dt == dt and world.time == pytest.approx(400 * dt)


def test_reported_velocity_is_planned_for_the_set_dt() -> None:
    seg = [Obstacle(0.3, Segment((0.0, 0.0), (0.3, 0.0), 1.0))]
    assert ObstacleSet(seg).velocities[0].tolist() == [1.0, 0.0]  # 0.3 m: three steps of 0.1 s
    short = ObstacleSet(seg, dt=0.5)  # 0.3 m within one step of 0.5 s: shortened to land at the end
    np.testing.assert_allclose(short.velocities[0], [0.6, 0.0])
    short.step(0.5)
    assert short.positions[0].tolist() == [0.3, 0.0] and short.velocities[0].tolist() == [0.0, 0.0]
    other = ObstacleSet(seg)
    other.step(0.5)  # a step of another length re-plans for it first, then it becomes the period
    assert other.positions[0].tolist() == [0.3, 0.0] and other.dt == 0.5
    other.reset()
    assert other.dt == 0.1 and other.velocities[0].tolist() == [1.0, 0.0]
    for bad in (0.0, -0.1, math.nan, math.inf):
        with pytest.raises(ValueError, match="dt"):
            ObstacleSet(seg, dt=bad)
        with pytest.raises(ValueError, match="dt"):
            ObstacleSet(seg).step(bad)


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
    offset=st.floats(0.0, 20.0),
)
# found by Hypothesis: the offset puts the obstacle 9e-10 m before a corner, within AT_EVENT: it takes the corner now
@example(pts=[(0.0, 6.103515625e-05), (2.0, 0.0)], speed=1.0, mode="loop", offset=2.0)
def test_waypoints_property(pts: list[tuple[float, float]], speed: float, mode: str, offset: float) -> None:
    arr = np.array(pts)
    closed = np.vstack([arr, arr[:1]]) if mode == "loop" else arr
    if np.any(np.hypot(*np.diff(closed, axis=0).T) < 1e-3):
        return
    model = Waypoints(arr, speed, loop=mode == "loop", stop_at_end=mode == "stop", offset=offset)
    world = ObstacleSet([Obstacle(0.3, model)])
    ref = SampledWaypoints(arr, speed, mode, offset)
    np.testing.assert_allclose(world.positions[0], ref.p, atol=1e-9)
    for _ in range(120):
        p0, v0 = world.positions[0], world.velocities[0]
        np.testing.assert_allclose(v0, ref.v, atol=1e-8)
        event_step = ref.lands or ref.stopped
        world.step(DT)
        ref.step()
        np.testing.assert_allclose(world.positions[0], ref.p, atol=1e-8)
        np.testing.assert_allclose(world.positions[0] - p0, v0 * DT, rtol=0, atol=1e-12)
        if event_step:  # an event step ends exactly on a waypoint (a stopped obstacle stays on the last)
            assert any(world.positions[0].tolist() == q.tolist() for q in arr)


@settings(max_examples=60, deadline=None)
@given(
    p=st.tuples(st.floats(-0.7, 0.7), st.floats(-0.7, 0.7)),
    v=st.tuples(st.floats(-4, 4), st.floats(-4, 4)),
)
def test_bouncing_property(p: tuple[float, float], v: tuple[float, float]) -> None:
    """Against a scalar reference; exactly inside the box; every reflection exactly on a wall at a step end."""
    lo, hi = np.array([-1.0, -1.0]) + 0.3, np.array([1.0, 1.0]) - 0.3  # the centre's box, as the model has it
    world = ObstacleSet([Obstacle(0.3, Bouncing(p, v, (-1.0, 1.0, -1.0, 1.0), 0.3))])
    rp, rv = np.array(p, dtype=float), np.array(v, dtype=float)
    for _ in range(100):
        p0, v0 = world.positions[0], world.velocities[0]
        world.step(DT)
        rp, held, rv = sampled_bounce(rp, rv, lo, hi, DT)
        np.testing.assert_allclose(v0, held, atol=1e-9)
        np.testing.assert_allclose(world.positions[0], rp, atol=1e-9)
        np.testing.assert_allclose(world.positions[0] - p0, v0 * DT, rtol=0, atol=1e-12)
        pos, v1 = world.positions[0], world.velocities[0]
        assert np.all(pos >= lo) and np.all(pos <= hi)  # never outside, not even by rounding
        reflected = v1 * v0 < 0
        assert np.all((pos == lo) | (pos == hi) | ~reflected)  # a reflected component stands on its wall
