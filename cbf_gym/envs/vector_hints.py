"""The motion hints of N worlds (what a predictor may know), padded as :class:`~cbf_gym.safety_state.SafetyBatch`'s."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.predict import REFLECT, REVERSE
from cbf_gym.world.scene_random import SceneDraw

__all__ = ["MotionHintRows", "draw_hints"]

Hint = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int8]]
_UNBOUNDED = (-math.inf, math.inf, -math.inf, math.inf)


def draw_hints(draws: Sequence[SceneDraw]) -> Hint:
    """``motion_hints`` of the obstacles of ``draws`` (all of one motion), read from the drawn arguments.

    The values :func:`~cbf_gym.control.predict.motion_hints` reads from the built models (tests check they are
    equal): a crossing (two-point ping-pong path) its speed, the box of its two points and :data:`REVERSE`; a
    bouncing disc the norm of its velocity and the arena shrunk by its radius; a static one speed 0; a waypoint
    loop NaN (not predictable).

    Args:
        draws: The scenes' draws.

    Returns:
        ``(speeds (T,) [m/s], boxes (T, 4) [m], rebound (T,))`` over the T obstacles, scene after scene.
    """
    motion, args = draws[0].motion if draws else "static", [a for d in draws for a in d.args]
    total = len(args)
    speeds = np.full(total, math.nan)
    boxes = np.tile(np.array(_UNBOUNDED), (total, 1))
    rebound = np.full(total, REFLECT, dtype=np.int8)
    if not total:
        return speeds, boxes, rebound
    if motion == "crossing":
        a, b = np.array([arg[0] for arg in args]), np.array([arg[1] for arg in args])
        speeds[:] = [arg[2] for arg in args]
        boxes[:, 0], boxes[:, 1] = np.minimum(a[:, 0], b[:, 0]), np.maximum(a[:, 0], b[:, 0])
        boxes[:, 2], boxes[:, 3] = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
        rebound[:] = REVERSE
    elif motion == "static":
        speeds[:] = 0.0
    elif motion == "bouncing":
        x0, x1, y0, y1 = draws[0].arena
        v = np.array([arg[1] for arg in args], dtype=np.float64)
        r = np.array([arg[2] for arg in args], dtype=np.float64)
        speeds[:] = np.hypot(v[:, 0], v[:, 1])
        boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3] = x0 + r, x1 - r, y0 + r, y1 - r
    return speeds, boxes, rebound


class MotionHintRows:
    """Per world, :func:`~cbf_gym.control.predict.motion_hints` of its scene, in padded (N, M) arrays.

    Padding (rows beyond a world's obstacles) holds SafetyBatch's values: NaN speed, an unbounded box, rebound 0.

    Args:
        n: Worlds N.
        m: Obstacle rows M.

    Attributes:
        speeds: Nominal speeds (N, M) [m/s].
        boxes: Boxes (x_lo, x_hi, y_lo, y_hi) each centre stays in, (N, M, 4) [m].
        rebound: What each obstacle does on its box's boundary, (N, M) int8.
    """

    def __init__(self, n: int, m: int) -> None:
        self._allocate(n, m)

    def _allocate(self, n: int, m: int) -> None:
        self.speeds = np.full((n, m), math.nan)
        self.boxes = np.tile(np.array(_UNBOUNDED), (n, m, 1))
        self.rebound = np.zeros((n, m), dtype=np.int8)

    def _grow(self, m: int) -> None:
        n, old_m = self.speeds.shape
        if old_m < m:
            old = (self.speeds, self.boxes, self.rebound)
            self._allocate(n, m)
            for new, arr in zip((self.speeds, self.boxes, self.rebound), old, strict=True):
                new[:, :old_m] = arr

    def copy_same_rows(self, rows: NDArray[np.intp], src: MotionHintRows) -> None:
        """Worlds ``rows`` take the hints of the same worlds of ``src`` (of the same N)."""
        m = src.speeds.shape[1]
        self._grow(m)
        if self.speeds.shape[1] == m:  # the usual case: whole rows, a single one as plain views
            index: int | NDArray[np.intp] = int(rows[0]) if len(rows) == 1 else rows
            self.speeds[index], self.boxes[index], self.rebound[index] = (
                src.speeds[index], src.boxes[index], src.rebound[index])
            return
        if self.speeds.shape[1] > m:  # the columns beyond src's are padding
            self.speeds[rows], self.boxes[rows], self.rebound[rows] = math.nan, _UNBOUNDED, 0
        self.speeds[rows, :m] = src.speeds[rows]
        self.boxes[rows, :m] = src.boxes[rows]
        self.rebound[rows, :m] = src.rebound[rows]

    def set_rows(self, rows: NDArray[np.intp], counts: Sequence[int], hints: Hint, m: int) -> None:
        """Worlds ``rows`` take ``counts`` consecutive obstacles each of ``hints`` (grown to ``m`` rows first)."""
        self._grow(m)
        m = self.speeds.shape[1]
        if m == 0:
            return
        if all(c == m for c in counts):  # no padding (every scene of a source has the same size)
            self.speeds[rows] = np.reshape(hints[0], (-1, m))
            self.boxes[rows] = np.reshape(hints[1], (-1, m, 4))
            self.rebound[rows] = np.reshape(hints[2], (-1, m))
            return
        self.speeds[rows], self.boxes[rows], self.rebound[rows] = math.nan, _UNBOUNDED, 0
        total = int(sum(counts))
        if total:
            starts = np.cumsum([0, *counts[:-1]])
            dest = np.repeat(rows * self.speeds.shape[1] - starts, counts) + np.arange(total)
            self.speeds.reshape(-1)[dest] = hints[0]
            self.boxes.reshape(-1, 4)[dest] = hints[1]
            self.rebound.reshape(-1)[dest] = hints[2]

    def views(self) -> Hint:
        """Read-only views ``(speeds, boxes, rebound)`` of the live hints (valid until the next reset)."""
        out = (self.speeds.view(), self.boxes.view(), self.rebound.view())
        for arr in out:
            arr.setflags(write=False)
        return out

    def frozen_copies(self) -> Hint:
        """Read-only copies ``(speeds, boxes, rebound)``."""
        out = (self.speeds.copy(), self.boxes.copy(), self.rebound.copy())
        for arr in out:
            arr.setflags(write=False)
        return out
