"""Obstacle prediction for the horizon layer: the env's sampled-motion rule, compiled (numba).

The env moves every obstacle with one velocity held over each control step; events (a disc touching a
wall, the end of a ping-pong segment, the end of a stopping path) land exactly on step ends: a step whose
nominal travel would pass the event point is shortened, same direction, to end on it, and the next step
leaves with the new velocity (see :mod:`cbf_gym.world.motion_compiled`). :func:`predict_world` reproduces
this rule from what a filter may know about each obstacle:

* its position and the velocity it holds over the coming step (every :class:`~cbf_gym.SafetyState`);
* its *motion hints* (optional :class:`~cbf_gym.SafetyState` fields, filled by the env from the scene,
  :func:`motion_hints`): nominal speed [m/s], the box its centre stays in ``(x_lo, x_hi, y_lo, y_hi)`` [m] and
  what happens on that box's boundary (:data:`REFLECT` the normal component, :data:`REVERSE` the whole
  velocity, or :data:`STOP`).

Without hints (or for a NaN speed: a motion no rule covers) the default is constant velocity, reflected
specularly by the known walls (the arena shrunk by the obstacle's radius), at the reported speed. The
prediction is exact (to rounding) for static, constant-velocity, bouncing, two-point ping-pong ("crossing")
and stopping-segment obstacles; it cannot know the corners of a waypoint loop or the turns of a user-defined
model. The numpy formulation of the same rule is the tests' oracle (``tests/oracles/predict.py``).

A :class:`Predictor` is the plug for a user's own prediction (one per world, run in Python by
:class:`~cbf_gym.control.horizon_layer.HorizonLayer`); :class:`ReflectingPredictor` is the default rule
behind that interface, for composing with it.

Example:
    >>> import numpy as np
    >>> out = np.empty((4, 1), dtype=np.complex128)
    >>> box = np.array([[-1.0, 1.0, -1.0, 1.0]])  # one obstacle, centre in [-1, 1]²
    >>> cache = np.empty(1, dtype=np.complex128), np.empty(1, dtype=np.complex128), np.empty(1)
    >>> predict_world(np.array([[0.85, 0.0]]), np.array([[1.0, 0.0]]), np.array([0.15]), np.ones(1, bool),
    ...               np.array([1.0]), box, np.zeros(1, np.int8), np.zeros((0, 2)), np.zeros(0),
    ...               np.zeros(0, bool), 0.1, out, *cache, False, 0.0)
    True
    >>> np.round(out[:, 0].real, 3).tolist()  # a shortened step lands on the wall, then back
    [0.85, 0.95, 1.0, 0.9]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cbf_gym.world.motion_compiled import AT_EVENT, wall_contact
from cbf_gym.world.obstacles import Bouncing, ConstantVelocity, Obstacle, Static, Waypoints

__all__ = [
    "REFLECT",
    "REVERSE",
    "STOP",
    "Predictor",
    "ReflectingPredictor",
    "motion_hints",
    "predict_world",
]

REFLECT, REVERSE, STOP = 0, 1, 2  # what an obstacle does on its box's boundary
Complex = NDArray[np.complex128]
F64 = NDArray[np.float64]
_INF_BOX = (-math.inf, math.inf, -math.inf, math.inf)


def motion_hints(obstacles: Sequence[Obstacle]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int8]]:
    """What a predictor may know of each obstacle's motion, read from the scene's motion models.

    Args:
        obstacles: The scene's obstacles.

    Returns:
        ``(speeds (N,) [m/s], boxes (N, 4) [m], rebound (N,))``. ``speed`` is NaN for a motion the rule
        cannot predict (waypoint loops, multi-point paths, user models): the predictor then uses the
        reported speed and the walls.
    """
    n = len(obstacles)
    speeds = np.full(n, math.nan)
    boxes = np.tile(np.array(_INF_BOX), (n, 1))
    rebound = np.zeros(n, dtype=np.int8)
    for i, o in enumerate(obstacles):
        m = o.motion
        if isinstance(m, Static):
            speeds[i] = 0.0
        elif isinstance(m, ConstantVelocity):
            speeds[i] = m.max_speed
        elif isinstance(m, Bouncing):
            lo, hi = m._lo, m._hi  # the box its centre bounces in
            speeds[i], boxes[i] = m.max_speed, (lo[0], hi[0], lo[1], hi[1])
        elif isinstance(m, Waypoints) and m.mode in ("pingpong", "stop") and len(m.points) == 2:
            p = m.points
            speeds[i] = m.speed
            boxes[i] = (p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max())
            rebound[i] = REVERSE if m.mode == "pingpong" else STOP
    for arr in (speeds, boxes, rebound):
        arr.setflags(write=False)
    return speeds, boxes, rebound


@njit(cache=True, nogil=True, error_model="numpy")
def _predict_step(z: complex, v: complex, vn: complex, speed: float, x_lo: float, x_hi: float, y_lo: float,
                  y_hi: float, rebound: int, dt: float) -> tuple[complex, complex, complex]:
    """One step of the sampled-motion rule for one obstacle: ``(z, v_step, v_nominal)`` at the next step."""
    z1 = z + v * dt
    x, y, vx, vy = z1.real, z1.imag, vn.real, vn.imag
    out_x = (vx > 0.0 and x >= x_hi - AT_EVENT) or (vx < 0.0 and x <= x_lo + AT_EVENT)
    out_y = (vy > 0.0 and y >= y_hi - AT_EVENT) or (vy < 0.0 and y <= y_lo + AT_EVENT)
    if out_x or out_y:
        if rebound == STOP:
            vx = vy = 0.0
        elif rebound == REVERSE:
            vx, vy = -vx, -vy
        else:
            if out_x:
                vx = -vx
            if out_y:
                vy = -vy
    t, xt, yt = wall_contact(x, y, vx, vy, x_lo, x_hi, y_lo, y_hi)
    vn1 = complex(vx, vy)
    if t == math.inf or speed * t > speed * dt + AT_EVENT:
        return z1, vn1, vn1
    return z1, (complex(xt, yt) - z1) / dt, vn1


@njit(cache=True, nogil=True, error_model="numpy")
def predict_world(positions: F64, velocities: F64, radii: F64, omask: NDArray[np.bool_], speeds: F64, boxes: F64,
                  rebound: NDArray[np.int8], normals: F64, offsets: F64, wmask: NDArray[np.bool_], dt: float,
                  out: Complex, out_v: NDArray[np.complex128], out_vn: NDArray[np.complex128], out_speed: F64,
                  cached: bool, tolerance: float) -> bool:
    """Predicted obstacle centres of one world at the next S step ends, written into ``out`` (S + 1, M).

    With ``cached``, ``out``/``out_v``/``out_vn``/``out_speed`` hold the previous step's prediction: if every obstacle
    is where, and as fast as, it predicted one step ago (to ``tolerance``; the velocity it predicted over the coming
    step is the track's chord over it, divided by dt), the track is shifted by one step and only its last step is
    predicted; else it is recomputed from the observation.

    Args:
        positions: Centres now (M, 2) [m].
        velocities: Velocities held over the coming step (M, 2) [m/s].
        radii: Radii (M,) [m].
        omask: Real obstacle columns (M,).
        speeds: Nominal speeds (M,) [m/s]; NaN: a motion no rule covers (the reported speed, the walls' box).
        boxes: Centre boxes (M, 4) ``(x_lo, x_hi, y_lo, y_hi)`` [m]; NaN rows: none known (the walls' box).
        rebound: :data:`REFLECT`, :data:`REVERSE` or :data:`STOP` per obstacle.
        normals: Wall normals (W, 2); the axis-aligned ones bound the default box.
        offsets: Wall offsets d (W,) [m].
        wmask: Real wall rows (W,).
        dt: Control period [s].
        out: Centres (S + 1, M), index 0 being now.
        out_v: The velocities held over the step after the track's last end (M,) [m/s] (the cache).
        out_vn: The nominal velocities after the track's last step (M,) [m/s] (the cache: with ``out_v`` all a
            shifted track needs to predict its new last step).
        out_speed: The nominal speeds used (M,) [m/s] (the cache).
        cached: The arrays hold the previous step's prediction.
        tolerance: Largest position [m] / velocity [m/s] mismatch at which the cached track is kept.

    Returns:
        Whether the track was recomputed (``False``: shifted).
    """
    s1, m = out.shape
    wx_lo, wx_hi, wy_lo, wy_hi = -math.inf, math.inf, -math.inf, math.inf
    for j in range(offsets.shape[0]):
        if not wmask[j]:
            continue
        nx, ny = normals[j, 0], normals[j, 1]
        if nx < -0.5:
            wx_lo = max(wx_lo, -offsets[j])
        elif nx > 0.5:
            wx_hi = min(wx_hi, offsets[j])
        if ny < -0.5:
            wy_lo = max(wy_lo, -offsets[j])
        elif ny > 0.5:
            wy_hi = min(wy_hi, offsets[j])
    shift = cached and s1 > 1
    if shift:
        for i in range(m):
            held = (out[2, i] - out[1, i]) / dt if s1 > 2 else out_v[i]  # predicted over the coming step
            if omask[i] and (abs(out[1, i] - complex(positions[i, 0], positions[i, 1])) > tolerance
                             or abs(held - complex(velocities[i, 0], velocities[i, 1])) > tolerance):
                shift = False
                break
    if shift:  # every row moves up one (row by row: contiguous); each obstacle's new last row is predicted below
        for k in range(s1 - 1):
            for i in range(m):
                out[k, i] = out[k + 1, i]
    for i in range(m):
        known = not math.isnan(speeds[i]) and not math.isnan(boxes[i, 0])
        if known:
            x_lo, x_hi, y_lo, y_hi = boxes[i, 0], boxes[i, 1], boxes[i, 2], boxes[i, 3]
        else:
            r = radii[i]
            x_lo, x_hi, y_lo, y_hi = wx_lo + r, wx_hi - r, wy_lo + r, wy_hi - r
        rb = int(rebound[i])
        if shift:
            if omask[i]:
                z, v, vn = _predict_step(out[s1 - 2, i], out_v[i], out_vn[i], out_speed[i], x_lo, x_hi, y_lo, y_hi,
                                         rb, dt)
            else:
                z, v, vn = out[s1 - 2, i], 0j, 0j
            out[s1 - 1, i], out_v[i], out_vn[i] = z, v, vn
            continue
        z = complex(positions[i, 0], positions[i, 1])
        v = complex(velocities[i, 0], velocities[i, 1])
        if not omask[i]:
            for k in range(s1):
                out[k, i] = z
            out_v[i], out_vn[i], out_speed[i] = 0j, 0j, 0.0
            continue
        reported = abs(v)
        speed = speeds[i]
        if math.isnan(speed):
            speed = reported
        vn = v / reported * speed if reported > 0.0 else 0j
        out_speed[i] = speed
        out[0, i] = z
        for k in range(1, s1):
            z, v, vn = _predict_step(z, v, vn, speed, x_lo, x_hi, y_lo, y_hi, rb, dt)
            out[k, i] = z
        out_v[i], out_vn[i] = v, vn
    return not shift


@runtime_checkable
class Predictor(Protocol):
    """Predicts obstacle centres over a horizon from a :class:`~cbf_gym.SafetyState` (plug your own)."""

    def reset(self) -> None:
        """Forget any cached prediction (called on the filter's reset)."""

    def track(self, state: Any, steps: int) -> Complex:
        """Obstacle centres at the next ``steps`` step ends, complex (steps + 1, N) [m]; index 0 is now."""


class ReflectingPredictor:
    """The default rule (:func:`predict_world`) behind the :class:`Predictor` interface, one world at a time.

    The layer runs this rule compiled inside its kernel when no predictor is given; use this class to wrap or
    compose the rule in a predictor of your own (the Python path, slower).
    """

    def reset(self) -> None:
        """Nothing is cached."""

    def track(self, state: Any, steps: int) -> Complex:
        """Obstacle centres at the next ``steps`` step ends, complex (steps + 1, N) [m]; index 0 is now."""
        n = state.n_obstacles
        speeds = getattr(state, "obstacle_speeds", None)
        boxes = getattr(state, "obstacle_boxes", None)
        rebound = getattr(state, "obstacle_rebound", None)
        walls = state.walls
        normals, offsets = (np.zeros((0, 2)), np.zeros(0)) if walls is None else (walls.normals, walls.offsets)
        out = np.empty((steps + 1, n), dtype=np.complex128)
        out_v, out_vn = np.empty(n, dtype=np.complex128), np.empty(n, dtype=np.complex128)
        predict_world(np.ascontiguousarray(state.obstacle_positions, dtype=np.float64),
                      np.ascontiguousarray(state.obstacle_velocities, dtype=np.float64),
                      np.ascontiguousarray(state.obstacle_radii, dtype=np.float64), np.ones(n, dtype=np.bool_),
                      np.full(n, math.nan) if speeds is None else np.asarray(speeds, dtype=np.float64),
                      np.full((n, 4), math.nan) if boxes is None else np.asarray(boxes, dtype=np.float64),
                      np.zeros(n, dtype=np.int8) if rebound is None else np.asarray(rebound, dtype=np.int8),
                      np.ascontiguousarray(normals, dtype=np.float64), np.ascontiguousarray(offsets, dtype=np.float64),
                      np.ones(offsets.shape[0], dtype=np.bool_), float(state.dt), out, out_v, out_vn, np.empty(n),
                      False, 0.0)
        return out
