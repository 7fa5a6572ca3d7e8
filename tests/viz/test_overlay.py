"""The filter overlay: it changes a rendered frame where its marks are drawn, and only there."""

from __future__ import annotations

import math

import matplotlib
import numpy as np
import pytest

from cbf_gym.core.certificates import Walls
from cbf_gym.envs import UnicycleNavEnv
from cbf_gym.safety_state import SafetyState
from cbf_gym.viz import View, action_path, draw_filter_overlay
from cbf_gym.viz.overlay import ACTIVE_COLOUR, EXECUTED_COLOUR
from cbf_gym.viz.rendering import _OBSTACLE, Renderer, Window

matplotlib.use("Agg")
BOUNDS = (-3.0, 3.0, -3.0, 3.0)
SIZE = 240
MARGIN = 6  # [px] around each mark's geometry: arrowheads, ring width, anti-aliasing


def _state() -> SafetyState:
    walls = Walls(np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]), np.full(4, 2.5))
    return SafetyState(time=1.0, robot=np.array([-1.0, -1.0, 0.0]), goal=np.array([2.0, 2.0, 0.0]),
                       robot_radius=0.25, lookahead=0.15, obstacle_positions=np.array([[0.8, -0.2], [-1.5, 1.5]]),
                       obstacle_velocities=np.zeros((2, 2)), obstacle_radii=np.array([0.4, 0.3]),
                       previous_action=np.zeros(2), walls=walls, v_max=2.0, omega_max=1.5, dt=0.1)


def _frame(state: SafetyState) -> tuple[np.ndarray, View]:
    renderer = Renderer(BOUNDS, size=SIZE)
    return renderer.draw(state, [], goal_tolerance=0.1), renderer.view


def _info(**extra: object) -> dict[str, object]:
    info: dict[str, object] = {"filter_proposed": np.array([2.0, -0.5]), "filter_executed": np.array([1.0, 1.2]),
                               "filter_correction": 1.9, "filter_intervened": True, "filter_plan": "searched",
                               "filter_active": (0,), "filter_feasible": True}
    info.update(extra)
    return info


def _changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.any(a != b, axis=2)


def _box(view: View, points: np.ndarray, pad: float) -> tuple[slice, slice]:
    """Rows and columns of the pixel bounding box of world ``points`` [m], widened by ``pad`` [px]."""
    px = np.array([view.to_pixel(float(x), float(y)) for x, y in points])
    c0, r0 = np.floor(px.min(axis=0) - pad).astype(int)
    c1, r1 = np.ceil(px.max(axis=0) + pad).astype(int)
    return slice(max(r0, 0), r1 + 1), slice(max(c0, 0), c1 + 1)


def _mask(view: View, boxes: list[tuple[slice, slice]]) -> np.ndarray:
    out = np.zeros((view.size, view.size), dtype=bool)
    for rows, cols in boxes:
        out[rows, cols] = True
    return out


def test_view_is_the_renderers_transform() -> None:
    scene = {"start": (0, 0, 0), "goal": (4, 0, 0), "obstacles": [{"position": (2, 1), "radius": 0.5}]}
    env = UnicycleNavEnv(scenario=scene, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    view = env._renderer.view
    assert view == View(env.layout.view_bounds(env._world.scene), frame.shape[0])
    col, row = view.to_pixel(2.0, 1.25)  # inside the obstacle disc
    assert tuple(frame[int(row), int(col)]) == _OBSTACLE
    assert view.to_pixel(2.0, 1.0, scale=2.0) == tuple(2.0 * c for c in view.to_pixel(2.0, 1.0))
    with pytest.raises(ValueError, match="bounds"):
        View((1.0, 0.0, 0.0, 1.0), 100)


def test_action_path_is_the_unicycle_arc() -> None:
    s = _state()
    straight = action_path(s, (2.0, 0.0), seconds=1.0, n=5)
    np.testing.assert_allclose(straight[[0, -1]], [[-0.85, -1.0], [1.15, -1.0]])
    spin = action_path(s, (0.0, 1.5), seconds=1.0)  # turn in place: the disc centre on a circle of radius l
    np.testing.assert_allclose(np.hypot(*(spin - s.robot[:2]).T), 0.15)
    back = action_path(s, (-1.0, 0.0))
    assert back[-1, 0] == pytest.approx(-1.85)
    arc = action_path(s, (1.0, 1.0), seconds=math.pi)  # half a circle of radius v/ω = 1 m: rear axle at (-1, 1)
    np.testing.assert_allclose(arc[-1], [-1.0 - 0.15, 1.0], atol=1e-12)


def test_overlay_changes_pixels_where_it_draws_and_only_there() -> None:
    state = _state()
    frame, view = _frame(state)
    before = frame.copy()
    info = _info(filter_active=(0, 2 + 1))  # obstacle 0 and wall 1 (x >= -2.5)
    out = draw_filter_overlay(frame, view, info, state, label=False)
    assert np.array_equal(frame, before), "the input frame is not modified"
    assert out.shape == frame.shape and out.dtype == np.uint8
    diff = _changed(out, frame)

    proposed = action_path(state, info["filter_proposed"])
    executed = action_path(state, info["filter_executed"])
    ring_r = 0.4 + (2 + 3 + 1) / view.px_per_m  # radius + gap + ring width (+ 1 px of blur) [px → m]
    ring = np.array([[0.8 - ring_r, -0.2 - ring_r], [0.8 + ring_r, -0.2 + ring_r]])
    wall = np.array([[-2.5, -3.0], [-2.5, 3.0]])
    regions = {"proposed": _box(view, proposed, MARGIN), "executed": _box(view, executed, MARGIN),
               "ring": _box(view, ring, 2), "wall": _box(view, wall, 4)}
    allowed = _mask(view, list(regions.values()))
    assert diff.any()
    assert not (diff & ~allowed).any(), f"{int((diff & ~allowed).sum())} pixels changed outside the marks"
    for name, (rows, cols) in regions.items():
        assert diff[rows, cols].sum() > 20, f"nothing drawn in the {name} region"
    # the other obstacle, not active, is untouched
    rows, cols = _box(view, np.array([[-1.5, 1.5]]), 0.3 * view.px_per_m + 3)
    assert not diff[rows, cols].any()
    # the executed arrow is solid, the ring amber
    tip_col, tip_row = view.to_pixel(*executed[-4])
    assert tuple(out[round(tip_row), round(tip_col)]) == EXECUTED_COLOUR
    ring_col, ring_row = view.to_pixel(0.8, -0.2 + 0.4 + 3.5 / view.px_per_m)
    assert np.abs(out[round(ring_row), round(ring_col)].astype(int) - ACTIVE_COLOUR).max() < 40


def test_ghost_shows_only_when_the_filter_changed_the_action() -> None:
    state = _state()
    frame, view = _frame(state)
    same = np.array([1.0, 1.2])
    agreed = draw_filter_overlay(frame, view, _info(filter_proposed=same, filter_active=()), state, label=False)
    alone = draw_filter_overlay(frame, view, {"filter_executed": same}, state, label=False)
    assert np.array_equal(agreed, alone)  # the ghost hides under the solid arrow
    changed = draw_filter_overlay(frame, view, _info(filter_active=()), state, label=False)
    col, row = (round(c) for c in view.to_pixel(*action_path(state, (2.0, -0.5))[-6]))
    ghost = changed[row, col].astype(int)
    bg = frame[row, col].astype(int)
    assert not np.array_equal(ghost, bg) and not np.array_equal(ghost, EXECUTED_COLOUR)  # translucent
    assert np.array_equal(alone[row, col], frame[row, col])


def test_plan_path_and_label() -> None:
    state = _state()
    frame, view = _frame(state)
    info = _info(filter_active=())
    plain = draw_filter_overlay(frame, view, info, state, label=False)
    plan = np.array([[0.0, 1.0], [0.5, 1.6], [1.0, 2.0]])
    with_plan = draw_filter_overlay(frame, view, info, state, plan_path=plan, label=False)
    extra = _changed(with_plan, plain)
    assert not (extra & ~_mask(view, [_box(view, plan, 4)])).any()
    for x, y in plan:
        col, row = (round(c) for c in view.to_pixel(x, y))
        assert extra[row - 1:row + 2, col - 1:col + 2].any()
    labelled = draw_filter_overlay(frame, view, info, state)
    text = _changed(labelled, plain)
    assert text.any() and not text[: SIZE - 24].any()  # the label: in the bottom strip only


def test_unfiltered_info_leaves_the_frame_unchanged() -> None:
    state = _state()
    frame, view = _frame(state)
    assert np.array_equal(draw_filter_overlay(frame, view, {"cost": 0.0}, state), frame)
    with pytest.raises(ValueError, match="uint8"):
        draw_filter_overlay(frame[:100], view, {}, state)


def test_human_mode_shows_the_same_overlaid_frame() -> None:
    state = _state()
    frame, view = _frame(state)
    out = draw_filter_overlay(frame, view, _info(), state, plan_path=[(0.0, 0.0), (1.0, 1.0)])
    window = Window(fps=10.0)
    window.show(out)
    assert np.array_equal(np.asarray(window._image.get_array()), out)
    window.close()
