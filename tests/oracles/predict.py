"""Obstacle prediction for the horizon layer: the env's sampled-motion rule, batched over worlds (pure numpy).

The env moves every obstacle with one velocity held over each control step; events (a disc touching a
wall, the end of a ping-pong segment, the end of a stopping path) land exactly on step ends: a step whose
nominal travel would pass the event point is shortened, same direction, to end on it, and the next step
leaves with the new velocity (see :mod:`cbf_gym.world.motion_compiled`). :func:`predict_tracks` reproduces
this rule from what a filter may know about each obstacle:

* its position and the velocity it holds over the coming step (every :class:`~cbf_gym.SafetyState`);
* its *motion hints* (optional :class:`~cbf_gym.SafetyState` fields, filled by the env from the scene):
  nominal speed [m/s], the box its centre stays in ``(x_lo, x_hi, y_lo, y_hi)`` [m] and what happens on
  that box's boundary (:data:`REFLECT` the normal component, :data:`REVERSE` the whole velocity, or
  :data:`STOP`).

Without hints the default is constant velocity, reflected specularly by the known walls (the arena shrunk
by the obstacle's radius), at the reported speed. The prediction is exact (to rounding) for static,
constant-velocity, bouncing, two-point ping-pong ("crossing") and stopping-segment obstacles; it cannot
know the corners of a waypoint loop or the turns of a user-defined model.

Example:
    >>> import numpy as np
    >>> box = np.array([[[-1.0, 1.0, -1.0, 1.0]]])  # one world, one obstacle, centre in [-1, 1]²
    >>> z = predict_tracks(np.array([[0.85 + 0j]]), np.array([[1.0 + 0j]]), np.array([[1.0]]), box,
    ...                    np.zeros((1, 1), dtype=np.int8), dt=0.1, steps=3)
    >>> np.round(z[0, :, 0].real, 3).tolist()  # a shortened step lands on the wall, then back
    [0.85, 0.95, 1.0, 0.9]
"""

from __future__ import annotations

import math
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.predict import motion_hints  # what the env hands a filter: data, not a formula
from cbf_gym.world.motion_compiled import AT_EVENT

__all__ = [
    "REFLECT",
    "REVERSE",
    "STOP",
    "Predictor",
    "ReflectingPredictor",
    "boxes_from_walls",
    "motion_hints",
    "predict_step",
    "predict_tracks",
]

REFLECT, REVERSE, STOP = 0, 1, 2  # what an obstacle does on its box's boundary
Complex = NDArray[np.complex128]
_INF_BOX = (-math.inf, math.inf, -math.inf, math.inf)


def boxes_from_walls(normals: NDArray[np.float64], offsets: NDArray[np.float64],
                     radii: NDArray[np.float64]) -> NDArray[np.float64]:
    """Obstacle-centre boxes from axis-aligned walls ``n·c ≤ d``, shrunk by each radius [m].

    Args:
        normals: Wall normals (..., W, 2) (padding rows zero).
        offsets: d (..., W) [m].
        radii: Obstacle radii (..., M) [m].

    Returns:
        Boxes (..., M, 4) ``(x_lo, x_hi, y_lo, y_hi)``; a side without an axis-aligned wall is ±inf.
    """
    nx, ny = normals[..., 0], normals[..., 1]
    inf = math.inf
    x_lo = np.where(nx < -0.5, -offsets, -inf).max(axis=-1, initial=-inf)[..., None]
    x_hi = np.where(nx > 0.5, offsets, inf).min(axis=-1, initial=inf)[..., None]
    y_lo = np.where(ny < -0.5, -offsets, -inf).max(axis=-1, initial=-inf)[..., None]
    y_hi = np.where(ny > 0.5, offsets, inf).min(axis=-1, initial=inf)[..., None]
    return np.stack(np.broadcast_arrays(x_lo + radii, x_hi - radii, y_lo + radii, y_hi - radii), axis=-1)


def predict_step(z: Complex, v_step: Complex, vn: Complex, speed: NDArray[np.float64], box: NDArray[np.float64],
                 rebound: NDArray[np.int8], dt: float) -> tuple[Complex, Complex, Complex]:
    """One step of the sampled-motion rule, element-wise over any leading shape.

    Args:
        z: Positions at the step's start [m].
        v_step: Velocities held over the step [m/s].
        vn: Nominal velocities (the direction and speed resumed after an event) [m/s].
        speed: Nominal speeds [m/s].
        box: Centre boxes (..., 4) [m].
        rebound: :data:`REFLECT`, :data:`REVERSE` or :data:`STOP` per obstacle.
        dt: Control period [s].

    Returns:
        ``(z, v_step, vn)`` at the next step's start.
    """
    z1 = z + v_step * dt
    x, y, vx, vy = z1.real, z1.imag, vn.real, vn.imag
    x_lo, x_hi, y_lo, y_hi = box[..., 0], box[..., 1], box[..., 2], box[..., 3]
    out_x = ((vx > 0.0) & (x >= x_hi - AT_EVENT)) | ((vx < 0.0) & (x <= x_lo + AT_EVENT))
    out_y = ((vy > 0.0) & (y >= y_hi - AT_EVENT)) | ((vy < 0.0) & (y <= y_lo + AT_EVENT))
    hit = out_x | out_y
    flip_x = np.where(rebound == REFLECT, out_x, hit)
    flip_y = np.where(rebound == REFLECT, out_y, hit)
    vx = np.where(flip_x, -vx, vx)
    vy = np.where(flip_y, -vy, vy)
    stop = hit & (rebound == STOP)
    vx = np.where(stop, 0.0, vx)
    vy = np.where(stop, 0.0, vy)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(vx > 0.0, (x_hi - x) / vx, np.where(vx < 0.0, (x_lo - x) / vx, math.inf))
        ty = np.where(vy > 0.0, (y_hi - y) / vy, np.where(vy < 0.0, (y_lo - y) / vy, math.inf))
        t = np.minimum(tx, ty)
        distance = np.where(np.isfinite(t), speed * t, math.inf)
    short = distance <= speed * dt + AT_EVENT
    xt, yt = x + vx * np.where(short, t, 0.0), y + vy * np.where(short, t, 0.0)
    xt = np.where((vx > 0.0) & (xt >= x_hi - AT_EVENT), x_hi,
                  np.where((vx < 0.0) & (xt <= x_lo + AT_EVENT), x_lo, np.clip(xt, x_lo, x_hi)))
    yt = np.where((vy > 0.0) & (yt >= y_hi - AT_EVENT), y_hi,
                  np.where((vy < 0.0) & (yt <= y_lo + AT_EVENT), y_lo, np.clip(yt, y_lo, y_hi)))
    vn1 = vx + 1j * vy
    v1 = np.where(short, ((xt + 1j * yt) - z1) / dt, vn1)
    return z1, v1, vn1


def _step_one(z: complex, v: complex, vn: complex, speed: float, box: tuple[float, float, float, float],
              rebound: int, dt: float) -> tuple[complex, complex, complex]:
    """:func:`predict_step` for one obstacle in scalar arithmetic (the single-world hot path)."""
    z1 = z + v * dt
    x, y, vx, vy = z1.real, z1.imag, vn.real, vn.imag
    x_lo, x_hi, y_lo, y_hi = box
    out_x = (vx > 0.0 and x >= x_hi - AT_EVENT) or (vx < 0.0 and x <= x_lo + AT_EVENT)
    out_y = (vy > 0.0 and y >= y_hi - AT_EVENT) or (vy < 0.0 and y <= y_lo + AT_EVENT)
    if out_x or out_y:
        if rebound == STOP:
            vx = vy = 0.0
        elif rebound == REVERSE:
            vx, vy = -vx, -vy
        else:
            vx, vy = (-vx if out_x else vx), (-vy if out_y else vy)
    tx = (x_hi - x) / vx if vx > 0.0 else ((x_lo - x) / vx if vx < 0.0 else math.inf)
    ty = (y_hi - y) / vy if vy > 0.0 else ((y_lo - y) / vy if vy < 0.0 else math.inf)
    t = min(tx, ty)
    vn1 = complex(vx, vy)
    if t == math.inf or speed * t > speed * dt + AT_EVENT:
        return z1, vn1, vn1
    xt, yt = x + vx * t, y + vy * t
    xt = x_hi if vx > 0.0 and xt >= x_hi - AT_EVENT else (x_lo if vx < 0.0 and xt <= x_lo + AT_EVENT
                                                           else min(max(xt, x_lo), x_hi))
    yt = y_hi if vy > 0.0 and yt >= y_hi - AT_EVENT else (y_lo if vy < 0.0 and yt <= y_lo + AT_EVENT
                                                           else min(max(yt, y_lo), y_hi))
    return z1, (complex(xt, yt) - z1) / dt, vn1


def _as_complex(xy: NDArray[np.float64]) -> Complex:
    """(N, 2) float [x, y] as complex x + iy (a view when the array is contiguous float64)."""
    arr = np.asarray(xy, dtype=np.float64)
    if arr.flags.c_contiguous and arr.shape[-1:] == (2,):
        return arr.view(np.complex128)[..., 0]
    return arr[..., 0] + 1j * arr[..., 1]


def nominal_velocity(vz: Complex, speed: NDArray[np.float64]) -> tuple[Complex, NDArray[np.float64]]:
    """Nominal velocities (the reported direction at the nominal speed) and the speeds used [m/s].

    A NaN speed (unknown motion) falls back on the reported speed.
    """
    reported = np.abs(vz)
    speed = np.where(np.isnan(speed), reported, speed)
    with np.errstate(divide="ignore", invalid="ignore"):
        vn = np.where(reported > 0.0, vz / reported * speed, 0.0)
    return vn, speed


def predict_tracks(z: Complex, vz: Complex, speed: NDArray[np.float64], box: NDArray[np.float64],
                   rebound: NDArray[np.int8], dt: float, steps: int) -> Complex:
    """Predicted obstacle centres at the next ``steps`` step ends, batched over worlds.

    Args:
        z: Positions now, complex (B, M) [m].
        vz: Velocities held over the coming step, complex (B, M) [m/s].
        speed: Nominal speeds (B, M) [m/s] (NaN: use ``|vz|``).
        box: Centre boxes (B, M, 4) [m].
        rebound: (B, M) :data:`REFLECT` / :data:`REVERSE` / :data:`STOP`.
        dt: Control period [s].
        steps: Horizon S [steps].

    Returns:
        Centres (B, S + 1, M) [m], index 0 being now.
    """
    vn, speed = nominal_velocity(vz, speed)
    out = np.empty((z.shape[0], steps + 1, z.shape[1]), dtype=np.complex128)
    out[:, 0] = z
    v = vz
    for k in range(steps):
        z, v, vn = predict_step(z, v, vn, speed, box, rebound, dt)
        out[:, k + 1] = z
    return out


@runtime_checkable
class Predictor(Protocol):
    """Predicts obstacle centres over a horizon from a :class:`~cbf_gym.SafetyState` (plug your own)."""

    def reset(self) -> None:
        """Forget any cached prediction (called on the filter's reset)."""

    def track(self, state: Any, steps: int) -> Complex:
        """Obstacle centres at the next ``steps`` step ends, complex (steps + 1, N) [m]; index 0 is now."""


class ReflectingPredictor:
    """The default predictor: the env's sampled-motion rule, with the state's motion hints if it has them.

    It caches its track: when the obstacles are where (and as fast as) it predicted one step earlier, it
    shifts the track and predicts a single new step at its end, else it recomputes the whole track.

    Args:
        tolerance: Largest position [m] / velocity [m/s] mismatch at which the cached track is kept.
    """

    def __init__(self, tolerance: float = 1e-6) -> None:
        self.tolerance = float(tolerance)
        self.reset()

    def reset(self) -> None:
        """Drop the cache."""
        self._z: Complex | None = None
        self._v: Complex | None = None
        self._vn: Complex | None = None
        self.recomputed = 0  # full recomputations since the reset (a misprediction or a new episode)

    def _hints(self, s: Any) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int8]]:
        n = s.n_obstacles
        speeds = getattr(s, "obstacle_speeds", None)
        boxes = getattr(s, "obstacle_boxes", None)
        rebound = getattr(s, "obstacle_rebound", None)
        speeds = np.full(n, math.nan) if speeds is None else np.asarray(speeds, dtype=np.float64)
        rebound = np.zeros(n, dtype=np.int8) if rebound is None else np.asarray(rebound, dtype=np.int8)
        if s.walls is not None and len(s.walls):
            wall_box = boxes_from_walls(s.walls.normals, s.walls.offsets, s.obstacle_radii)
        else:
            wall_box = np.tile(np.array(_INF_BOX), (n, 1))
        if boxes is None:
            boxes = wall_box
        else:  # unknown motions (NaN speed) use the walls
            boxes = np.where(np.isnan(speeds)[:, None], wall_box, np.asarray(boxes, dtype=np.float64))
        return speeds, boxes, rebound

    def track(self, state: Any, steps: int) -> Complex:
        """Obstacle centres at the next ``steps`` step ends, complex (steps + 1, N) [m] (read-only)."""
        z, vz = _as_complex(state.obstacle_positions), _as_complex(state.obstacle_velocities)
        n = z.shape[0]
        cz, cv, cvn = self._z, self._v, self._vn
        dt = float(state.dt)
        tol = self.tolerance
        if (cz is not None and cv is not None and cvn is not None and cz.shape == (steps + 1, n)
                and (not n or (np.abs(cz[1] - z).max() <= tol and np.abs(cv[1] - vz).max() <= tol))):
            zl, vl, nl = cz[-1].tolist(), cv[-1].tolist(), cvn[-1].tolist()
            speeds, boxes, rebound = self._cache_hints
            for i in range(n):
                zl[i], vl[i], nl[i] = _step_one(zl[i], vl[i], nl[i], speeds[i], boxes[i], rebound[i], dt)
            for arr in (cz, cv, cvn):
                arr[:-1] = arr[1:]
            cz[-1], cv[-1], cvn[-1] = zl, vl, nl
            return cz
        speeds, boxes, rebound = self._hints(state)
        vn, speeds = nominal_velocity(vz, speeds)
        self._cache_hints = (speeds.tolist(), [tuple(b) for b in boxes.tolist()], rebound.tolist())
        out_z = np.empty((steps + 1, n), dtype=np.complex128)
        out_v, out_vn = np.empty_like(out_z), np.empty_like(out_z)
        out_z[0], out_v[0], out_vn[0] = z, vz, vn
        for i, (sp, bx, rb) in enumerate(zip(*self._cache_hints, strict=True)):
            a, b, c = complex(z[i]), complex(vz[i]), complex(vn[i])
            for k in range(steps):
                a, b, c = _step_one(a, b, c, sp, bx, rb, dt)
                out_z[k + 1, i], out_v[k + 1, i], out_vn[k + 1, i] = a, b, c
        self._z, self._v, self._vn = out_z, out_v, out_vn
        self.recomputed += 1
        return out_z
