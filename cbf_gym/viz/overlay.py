"""What the filter did, drawn onto a rendered frame: proposed and executed action, active barriers, the plan.

A pure function of data: the RGB frame the env's renderer made, its :class:`~cbf_gym.viz.rendering.View`
(world → pixel transform), the step's ``info`` (the ``filter_*`` keys of :class:`cbf_gym.SafetyFilter`) and the
:class:`~cbf_gym.safety_state.SafetyState` the frame shows. It never sees the filter object.

What is drawn (all from the robot's pose in ``state``, i.e. the pose the frame shows):

- **Actions as arcs.** An action (v [m/s], ω [rad/s]) is drawn as the path the robot's disc centre would follow
  holding it for ``seconds`` (default 1 s, the same second of motion as the obstacles' velocity arrows), ending in
  an arrowhead: its length is ∝ ``|v|``, it bends with curvature ω/v, it points backward when v < 0, and a turn in
  place (v = 0) is the short arc of radius l (the lookahead) that the disc centre sweeps around the rear axle.
  A (near) zero action is a small ring at the disc centre. The *proposed* action (``filter_proposed``) is a
  translucent ghost, the *executed* one (``filter_executed``) a solid arrow on top: where the filter did not
  intervene the ghost hides under the solid arrow, so a visible ghost *is* an intervention.
- **Active barrier rows** (``filter_active``: indices, obstacles first, then walls): an amber ring around each
  such obstacle, an amber band along each such wall.
- **The verified plan** (optional ``plan_path``: (x [m], y [m]) points over the horizon T): a teal dotted path.
- **A label** (optional): ``plan <kind>  |du| <correction>  active <count>`` in the frame's lower-left corner.

Pixels away from these marks are left exactly as they were (the marks are drawn on a 2× nearest-neighbour copy and
reduced back, so untouched 2×2 blocks average to their old value).

Example:
    >>> import numpy as np
    >>> from cbf_gym.safety_state import SafetyState
    >>> from cbf_gym.viz.rendering import Renderer
    >>> state = SafetyState(time=0.0, robot=np.zeros(3), goal=np.array([3.0, 2.0, 0.0]),
    ...                     robot_radius=0.25, lookahead=0.15, obstacle_positions=np.array([[1.5, 1.0]]),
    ...                     obstacle_velocities=np.zeros((1, 2)), obstacle_radii=np.array([0.4]),
    ...                     previous_action=np.zeros(2), walls=None, v_max=2.0, omega_max=1.5, dt=0.1)
    >>> renderer = Renderer((-1.0, 4.0, -1.0, 3.0), size=120)
    >>> frame = renderer.draw(state, [], goal_tolerance=0.1)
    >>> info = {"filter_proposed": np.array([2.0, 0.0]), "filter_executed": np.array([1.0, 0.5]),
    ...         "filter_active": (0,), "filter_plan": "qp", "filter_correction": 1.1}
    >>> out = draw_filter_overlay(frame, renderer.view, info, state)
    >>> out.shape == frame.shape, bool((out != frame).any())
    (True, True)
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cbf_gym.safety_state import SafetyState
from cbf_gym.viz.rendering import View

__all__ = ["ACTIVE_COLOUR", "EXECUTED_COLOUR", "PLAN_COLOUR", "PROPOSED_ALPHA", "action_path", "draw_filter_overlay"]

EXECUTED_COLOUR = (120, 40, 170)  # solid arrow: what the env executed
PROPOSED_ALPHA = 0.45  # the proposed (ghost) arrow: the executed colour at this opacity
ACTIVE_COLOUR = (245, 165, 0)  # rings / bands of the active barrier rows
PLAN_COLOUR = (0, 150, 150)  # the verified plan's path
_LABEL_COLOUR = (30, 30, 30)
_LABEL_BOX = (255, 255, 255)
_S = 2  # supersampling factor of the marks
_ARC_POINTS = 24  # points along an action arc


def action_path(state: SafetyState, action: ArrayLike, seconds: float = 1.0, n: int = _ARC_POINTS
                ) -> NDArray[np.float64]:
    """Positions of the disc centre while holding ``action`` from the pose in ``state`` (exact unicycle arc).

    Args:
        state: Gives the rear-axle pose (x, y, θ) [m, m, rad] and the lookahead l [m].
        action: Physical (v [m/s], ω [rad/s]).
        seconds: How long the action is held [s].
        n: Number of points (≥ 2).

    Returns:
        Shape (n, 2) [m], the first point the disc centre now.

    Example:
        >>> import numpy as np
        >>> s = SafetyState(time=0.0, robot=np.zeros(3), goal=np.ones(3), robot_radius=0.25, lookahead=0.15,
        ...                 obstacle_positions=np.zeros((0, 2)), obstacle_velocities=np.zeros((0, 2)),
        ...                 obstacle_radii=np.zeros(0), previous_action=np.zeros(2), walls=None,
        ...                 v_max=2.0, omega_max=1.5, dt=0.1)
        >>> action_path(s, (2.0, 0.0), seconds=1.0, n=3).round(3).tolist()
        [[0.15, 0.0], [1.15, 0.0], [2.15, 0.0]]
    """
    v, w = (float(a) for a in np.asarray(action, dtype=np.float64).reshape(2))
    x0, y0, th0 = (float(a) for a in state.robot)
    t = np.linspace(0.0, float(seconds), max(int(n), 2))
    th = th0 + w * t
    if abs(w) > 1e-9:
        x = x0 + v / w * (np.sin(th) - math.sin(th0))
        y = y0 - v / w * (np.cos(th) - math.cos(th0))
    else:
        x, y = x0 + v * t * math.cos(th0), y0 + v * t * math.sin(th0)
    return np.stack([x + state.lookahead * np.cos(th), y + state.lookahead * np.sin(th)], axis=1)


_INK = 255  # marks are drawn with this value on a greyscale mask, then pasted in their colour and opacity


def _layer(img: Any, colour: tuple[int, int, int], alpha: float, paint: Any) -> None:
    """Paint one mark on a mask and paste it onto ``img`` in ``colour`` at opacity ``alpha`` (no double painting)."""
    from PIL import Image, ImageDraw

    mask = Image.new("L", img.size, 0)
    paint(ImageDraw.Draw(mask))
    box = mask.getbbox()
    if box is None:
        return
    mask = mask.crop(box)  # paste only where the mark is: a full-frame paste costs ~15 ms
    if alpha < 1.0:
        mask = mask.point(lambda v: round(v * alpha))
    img.paste(colour, box, mask)


def _arrow(draw: Any, view: View, points: NDArray[np.float64], width: int) -> None:
    """A polyline through ``points`` [m] ending in an arrowhead; a ring when it is shorter than 3 px."""
    px = [view.to_pixel(float(x), float(y), _S) for x, y in points]
    length = sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in itertools.pairwise(px))
    if length < 3.0 * _S:
        cx, cy = px[0]
        r = 3.0 * _S
        draw.ellipse([cx - r, cy - r, cx + r, cy + r], outline=_INK, width=width)
        return
    head = 4.0 * width
    # the head's direction: from the point about one head length back along the path to the tip
    bx, by = px[-1]
    back, k = 0.0, len(px) - 1
    while k > 0 and back < head:
        back += math.hypot(px[k][0] - px[k - 1][0], px[k][1] - px[k - 1][1])
        k -= 1
    ax, ay = px[k]
    norm = math.hypot(bx - ax, by - ay) or 1.0
    ux, uy = (bx - ax) / norm, (by - ay) / norm
    shaft = [p for p in px[:-1] if (bx - p[0]) * ux + (by - p[1]) * uy > 0.8 * head]  # stop where the head starts
    shaft.append((bx - 0.8 * head * ux, by - 0.8 * head * uy))
    if len(shaft) >= 2:
        draw.line(shaft, fill=_INK, width=width, joint="curve")
    draw.polygon([(bx, by), (bx - head * ux + 0.55 * head * uy, by - head * uy - 0.55 * head * ux),
                  (bx - head * ux - 0.55 * head * uy, by - head * uy + 0.55 * head * ux)], fill=_INK)


def _wall_ends(view: View, normal: Sequence[float], offset: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """The wall line n·c = d clipped to the view's square [m] (as the renderer draws it)."""
    nx, ny = normal
    cx, cy = (view.bounds[0] + view.bounds[1]) / 2.0, (view.bounds[2] + view.bounds[3]) / 2.0
    half = view.span / 2.0
    if abs(ny) > abs(nx):
        return ((cx - half, (offset - nx * (cx - half)) / ny), (cx + half, (offset - nx * (cx + half)) / ny))
    return (((offset - ny * (cy - half)) / nx, cy - half), ((offset - ny * (cy + half)) / nx, cy + half))


def _active(draw: Any, view: View, state: SafetyState, rows: Sequence[int]) -> None:
    """Rings around the active obstacles, bands along the active walls."""
    n = state.n_obstacles
    for row in sorted({int(r) for r in rows}):
        if 0 <= row < n:
            cx, cy = view.to_pixel(*state.obstacle_positions[row].tolist(), _S)
            r = float(state.obstacle_radii[row]) * view.px_per_m * _S + 5.0 * _S  # a 3 px ring, 2 px off the disc
            draw.ellipse([cx - r, cy - r, cx + r, cy + r], outline=_INK, width=3 * _S)
        elif state.walls is not None and 0 <= row - n < len(state.walls.offsets):
            j = row - n
            a, b = _wall_ends(view, state.walls.normals[j].tolist(), float(state.walls.offsets[j]))
            draw.line([view.to_pixel(*a, _S), view.to_pixel(*b, _S)], fill=_INK, width=6 * _S)


def _plan(draw: Any, view: View, plan_path: ArrayLike) -> None:
    pts = np.asarray(plan_path, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0:
        return
    px = [view.to_pixel(float(x), float(y), _S) for x, y in pts]
    if len(px) >= 2:
        draw.line(px, fill=_INK // 2, width=_S, joint="curve")  # a faint line joining the dots
    r = 1.6 * _S
    for cx, cy in px:
        draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=_INK)


def _label(info: Mapping[str, Any]) -> str:
    parts = [f"plan {info.get('filter_plan', 'n/a')}"]
    if "filter_correction" in info:
        parts.append(f"|du| {float(info['filter_correction']):.2f}")
    if "filter_active" in info:
        parts.append(f"active {len(info['filter_active'])}")
    if info.get("filter_feasible", True) is False:
        parts.append("INFEASIBLE")
    return "  ".join(parts)


def draw_filter_overlay(
    frame: NDArray[np.uint8],
    view: View,
    info: Mapping[str, Any],
    state: SafetyState,
    plan_path: ArrayLike | None = None,
    *,
    seconds: float = 1.0,
    label: bool = True,
) -> NDArray[np.uint8]:
    """A copy of ``frame`` with what the filter did on the step drawn on it (see the module docstring).

    Args:
        frame: An RGB frame from the env's renderer, shape (size, size, 3), uint8 (not modified).
        view: Its world → pixel transform (:attr:`cbf_gym.viz.rendering.Renderer.view`; or
            ``View(bounds, size)`` with the bounds the env rendered).
        info: The step's info; reads ``filter_proposed`` and ``filter_executed`` (physical (v [m/s], ω [rad/s])),
            ``filter_active``, and for the label ``filter_plan``, ``filter_correction``, ``filter_feasible``.
            Missing keys draw nothing (an unfiltered env's info, with no ``filter_*`` key, gives the frame back
            unchanged).
        state: The safety state the frame shows (the pose after the step whose ``info`` this is).
        plan_path: Optional points (x [m], y [m]) of the verified plan over T, shape (K, 2); ``None``: not drawn.
        seconds: How long each action arc is held [s] (its length is ``seconds`` × ``|v|``).
        label: Write the plan kind, the correction [physical units] and the number of active rows in the
            lower-left corner.

    Returns:
        A new RGB array of the frame's shape.

    Raises:
        ValueError: If ``frame`` is not (view.size, view.size, 3) uint8.
    """
    from PIL import Image, ImageDraw  # lazy: only rendering needs Pillow

    frame = np.asarray(frame)
    if frame.shape != (view.size, view.size, 3) or frame.dtype != np.uint8:
        raise ValueError(f"frame must be ({view.size}, {view.size}, 3) uint8 for this view, "
                         f"got {frame.shape} {frame.dtype}")
    img = Image.fromarray(np.ascontiguousarray(frame)).resize((view.size * _S,) * 2, Image.Resampling.NEAREST)
    if plan_path is not None:
        _layer(img, PLAN_COLOUR, 0.9, lambda d: _plan(d, view, plan_path))
    rows = tuple(info.get("filter_active", ()))
    if rows:
        _layer(img, ACTIVE_COLOUR, 0.9, lambda d: _active(d, view, state, rows))
    if "filter_proposed" in info:
        path = action_path(state, info["filter_proposed"], seconds)
        _layer(img, EXECUTED_COLOUR, PROPOSED_ALPHA, lambda d: _arrow(d, view, path, 3 * _S))
    if "filter_executed" in info:
        path = action_path(state, info["filter_executed"], seconds)
        _layer(img, EXECUTED_COLOUR, 1.0, lambda d: _arrow(d, view, path, 3 * _S))
    img = img.reduce(_S)
    if label and any(str(k).startswith("filter_") for k in info):
        draw = ImageDraw.Draw(img)
        text = _label(info)
        x0, y0, x1, y1 = draw.textbbox((6, view.size - 18), text)
        draw.rectangle([x0 - 3, y0 - 2, x1 + 3, y1 + 2], fill=_LABEL_BOX)
        draw.text((6, view.size - 18), text, fill=_LABEL_COLOUR)
    return np.array(img, dtype=np.uint8)
