"""Frames of the navigation world: ``rgb_array`` images (Pillow) and a ``human`` window (matplotlib).

The drawing libraries are imported lazily, on the first frame, so ``import cbf_gym`` never loads
them. A frame is drawn from a :class:`~cbf_gym.safety_state.SafetyState` and the recent history of
positions only, like any other reader of the world: the robot disc with its heading and its
rear-axle point, the obstacles with velocity arrows (one second of motion), the goal with its
tolerance circle and heading, the walls, and trails that fade with age.

Example:
    >>> import numpy as np
    >>> from cbf_gym.safety_state import SafetyState
    >>> state = SafetyState(time=0.0, robot=np.zeros(3), goal=np.array([3.0, 2.0, 0.0]),
    ...                     robot_radius=0.25, lookahead=0.15,
    ...                     obstacle_positions=np.array([[1.5, 1.0]]),
    ...                     obstacle_velocities=np.array([[0.0, 0.5]]), obstacle_radii=np.array([0.4]),
    ...                     previous_action=np.zeros(2), walls=None, v_max=2.0, omega_max=1.5, dt=0.1)
    >>> frame = Renderer((-1.0, 4.0, -1.0, 3.0), size=120).draw(state, [], goal_tolerance=0.1)
    >>> frame.shape, frame.dtype.name
    ((120, 120, 3), 'uint8')
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.safety_state import SafetyState

__all__ = ["Renderer", "Trail", "View", "Window"]

Trail = Sequence[tuple[complex, NDArray[np.complex128]]]  # per past step: robot centre, obstacle centres

_SUPERSAMPLE = 2  # drawn this many times larger, then reduced: cheap anti-aliasing
_ARROW_SECONDS = 1.0  # [s] a velocity arrow shows this much motion
_BACKGROUND = (250, 250, 247)
_GRID = (228, 228, 224)
_WALL = (60, 60, 60)
_ROBOT = (70, 130, 220)
_ROBOT_EDGE = (20, 50, 110)
_OBSTACLE = (235, 120, 100)
_OBSTACLE_EDGE = (140, 40, 30)
_GOAL = (40, 160, 80)
_TEXT = (30, 30, 30)


def _fade(colour: tuple[int, int, int], alpha: float) -> tuple[int, int, int]:
    """``colour`` blended into the background, alpha ∈ [0, 1] (1 = full colour)."""
    return tuple(round(b + (c - b) * alpha) for c, b in zip(colour, _BACKGROUND, strict=True))  # type: ignore[return-value]


@dataclass(frozen=True)
class View:
    """The world → pixel transform of a square frame (what :class:`Renderer` draws with).

    The longer side of ``bounds`` fills the frame; the shorter one is centred. Pixel coordinates are
    (column, row) with the origin at the top-left corner of the frame and rows growing downward (y up in the world).

    Attributes:
        bounds: The shown rectangle (x_min, x_max, y_min, y_max) [m].
        size: Frame width and height [px].

    Example:
        >>> View((0.0, 4.0, 0.0, 2.0), size=100).to_pixel(2.0, 1.0)
        (50.0, 50.0)
        >>> View((0.0, 4.0, 0.0, 2.0), size=100).px_per_m
        25.0
    """

    bounds: tuple[float, float, float, float]
    size: int

    def __post_init__(self) -> None:
        x0, x1, y0, y1 = self.bounds
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"bounds must have x_min < x_max and y_min < y_max, got {self.bounds}")
        if self.size < 16:
            raise ValueError(f"size must be >= 16 px, got {self.size}")

    @property
    def span(self) -> float:
        """Side of the shown square [m]."""
        x0, x1, y0, y1 = self.bounds
        return max(x1 - x0, y1 - y0)

    @property
    def px_per_m(self) -> float:
        """Scale [px/m] on the frame."""
        return self.size / self.span

    def to_pixel(self, x: float, y: float, scale: float = 1.0) -> tuple[float, float]:
        """World point (x [m], y [m]) → (column [px], row [px]) on a frame ``scale`` times ``size``."""
        x0, x1, y0, y1 = self.bounds
        half = self.span / 2.0
        px = self.size * scale / self.span
        return ((x - (x0 + x1) / 2.0 + half) * px, ((y0 + y1) / 2.0 + half - y) * px)


class Renderer:
    """Draws frames of a fixed world rectangle.

    Args:
        bounds: The shown rectangle (x_min, x_max, y_min, y_max) [m]; the longer side fills the frame.
        size: Frame width and height [px].

    Attributes:
        view: The world → pixel transform of its frames (for overlays, :mod:`cbf_gym.viz.overlay`).
    """

    def __init__(self, bounds: tuple[float, float, float, float], size: int = 480) -> None:
        x0, x1, y0, y1 = bounds
        self.view = View((float(x0), float(x1), float(y0), float(y1)), int(size))  # validates
        self.size = int(size)
        span = max(x1 - x0, y1 - y0)
        self._cx, self._cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
        self._px = self.size * _SUPERSAMPLE / span  # [px/m] on the supersampled canvas
        self._half = span / 2.0

    def _xy(self, x: float, y: float) -> tuple[float, float]:
        """World [m] to canvas pixels (y up)."""
        return ((x - self._cx + self._half) * self._px, (self._cy + self._half - y) * self._px)

    def _disc(self, draw: Any, x: float, y: float, r: float, fill: Any, outline: Any, width: int) -> None:
        px, py = self._xy(x, y)
        rp = max(r * self._px, 1.0)
        draw.ellipse([px - rp, py - rp, px + rp, py + rp], fill=fill, outline=outline, width=width)

    def _arrow(self, draw: Any, x: float, y: float, dx: float, dy: float, colour: Any, width: int) -> None:
        length = math.hypot(dx, dy)
        if length * self._px < 2.0:
            return
        (ax, ay), (bx, by) = self._xy(x, y), self._xy(x + dx, y + dy)
        draw.line([(ax, ay), (bx, by)], fill=colour, width=width)
        ux, uy = (bx - ax) / (length * self._px), (by - ay) / (length * self._px)
        head = 5.0 * width
        draw.polygon([(bx, by), (bx - head * ux + 0.5 * head * uy, by - head * uy - 0.5 * head * ux),
                      (bx - head * ux - 0.5 * head * uy, by - head * uy + 0.5 * head * ux)], fill=colour)

    def _grid_and_walls(self, draw: Any, state: SafetyState, s: int) -> None:
        lo_x, hi_x = self._cx - self._half, self._cx + self._half
        lo_y, hi_y = self._cy - self._half, self._cy + self._half
        for gx in range(math.ceil(lo_x), math.floor(hi_x) + 1):
            draw.line([self._xy(gx, lo_y), self._xy(gx, hi_y)], fill=_GRID, width=s)
        for gy in range(math.ceil(lo_y), math.floor(hi_y) + 1):
            draw.line([self._xy(lo_x, gy), self._xy(hi_x, gy)], fill=_GRID, width=s)
        if state.walls is None:
            return
        for (nx, ny), d in zip(state.walls.normals.tolist(), state.walls.offsets.tolist(), strict=True):
            if abs(ny) > abs(nx):  # n·c = d as y(x)
                ends = [(x, (d - nx * x) / ny) for x in (lo_x, hi_x)]
            else:
                ends = [((d - ny * y) / nx, y) for y in (lo_y, hi_y)]
            draw.line([self._xy(*ends[0]), self._xy(*ends[1])], fill=_WALL, width=3 * s)

    def _trails(self, draw: Any, trail: Trail, s: int) -> None:
        n = len(trail)
        for k in range(1, n):
            alpha = k / n
            (c0, z0), (c1, z1) = trail[k - 1], trail[k]
            draw.line([self._xy(c0.real, c0.imag), self._xy(c1.real, c1.imag)], fill=_fade(_ROBOT, alpha),
                      width=2 * s)
            colour = _fade(_OBSTACLE, alpha)
            for a, b in zip(z0.tolist(), z1.tolist(), strict=True):
                draw.line([self._xy(a.real, a.imag), self._xy(b.real, b.imag)], fill=colour, width=s)

    def _goal(self, draw: Any, goal: NDArray[np.float64], tolerance: float, s: int) -> None:
        gx, gy, gth = goal.tolist()
        self._disc(draw, gx, gy, max(tolerance, 3.0 / self._px * s), None, _GOAL, 2 * s)
        arm = 0.2
        draw.line([self._xy(gx - arm, gy), self._xy(gx + arm, gy)], fill=_GOAL, width=s)
        draw.line([self._xy(gx, gy - arm), self._xy(gx, gy + arm)], fill=_GOAL, width=s)
        self._arrow(draw, gx, gy, 0.45 * math.cos(gth), 0.45 * math.sin(gth), _GOAL, 2 * s)

    def _robot(self, draw: Any, state: SafetyState, s: int) -> None:
        x, y, th = state.robot.tolist()
        c, sn = math.cos(th), math.sin(th)
        cx, cy = x + state.lookahead * c, y + state.lookahead * sn
        r = state.robot_radius
        self._disc(draw, cx, cy, r, _fade(_ROBOT, 0.55), _ROBOT_EDGE, 2 * s)
        draw.line([self._xy(cx, cy), self._xy(cx + r * c, cy + r * sn)], fill=_ROBOT_EDGE, width=2 * s)
        draw.line([self._xy(x, y), self._xy(cx, cy)], fill=_ROBOT_EDGE, width=s)
        self._disc(draw, x, y, 2.5 * s / self._px, _ROBOT_EDGE, _ROBOT_EDGE, 1)  # rear axle

    def draw(self, state: SafetyState, trail: Trail, goal_tolerance: float) -> NDArray[np.uint8]:
        """One frame.

        Args:
            state: What to draw.
            trail: Past positions, oldest first (may be empty).
            goal_tolerance: Radius of the goal circle [m].

        Returns:
            An RGB image, shape (size, size, 3), uint8 (a new array).
        """
        from PIL import Image, ImageDraw  # lazy: only rendering needs Pillow

        s = _SUPERSAMPLE
        img = Image.new("RGB", (self.size * s, self.size * s), _BACKGROUND)
        draw = ImageDraw.Draw(img)
        self._grid_and_walls(draw, state, s)
        self._trails(draw, trail, s)
        self._goal(draw, state.goal, goal_tolerance, s)
        for (ox, oy), (vx, vy), r in zip(state.obstacle_positions.tolist(), state.obstacle_velocities.tolist(),
                                         state.obstacle_radii.tolist(), strict=True):
            self._disc(draw, ox, oy, r, _OBSTACLE, _OBSTACLE_EDGE, 2 * s)
            self._arrow(draw, ox, oy, vx * _ARROW_SECONDS, vy * _ARROW_SECONDS, _OBSTACLE_EDGE, 2 * s)
        self._robot(draw, state, s)
        img = img.reduce(s)
        ImageDraw.Draw(img).text((6, 4), f"t = {state.time:.1f} s", fill=_TEXT)
        return np.array(img, dtype=np.uint8)


class Window:
    """A matplotlib window that shows frames at ``fps`` (``render_mode="human"``).

    Without an interactive backend (e.g. headless, Agg) frames are drawn off-screen and nothing
    waits, so ``human`` mode also runs in tests.

    Args:
        fps: Frames per second [1/s].
    """

    def __init__(self, fps: float) -> None:
        import matplotlib.pyplot as plt  # lazy: only the human mode needs matplotlib

        self._plt = plt
        self.fps = float(fps)
        self.fig, self.ax = plt.subplots(figsize=(5, 5))
        self.ax.set_axis_off()
        self.fig.subplots_adjust(0, 0, 1, 1)
        self._image: Any = None
        self.interactive = self.fig.canvas.required_interactive_framework is not None

    def show(self, frame: NDArray[np.uint8]) -> None:
        """Display ``frame`` (and wait 1/fps when the window is interactive)."""
        if self._image is None:
            self._image = self.ax.imshow(frame)
        else:
            self._image.set_data(frame)
        if self.interactive:
            self.fig.canvas.draw_idle()
            self._plt.pause(1.0 / self.fps)
        else:
            self.fig.canvas.draw()

    def close(self) -> None:
        """Close the window."""
        self._plt.close(self.fig)
