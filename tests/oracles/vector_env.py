"""Oracle: the native vector env's step in numpy (the former ``compiled=False`` path), formula by formula.

:class:`NumpyVectorEnv` is :class:`~cbf_gym.envs.vector.UnicycleNavVectorEnv` with its compiled stages (arc
step, obstacle motion, geometry and sweep, observation) replaced by the numpy functions below, the single env's
formulas (:mod:`cbf_gym.core.dynamics`, ``tests/oracles/sweep.py``) applied to N worlds at once. Arrays carry
the batch on axis 0; obstacles on axis 1 (padded rows masked by the caller).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.plan_geometry import SMALL_TURN as _SMALL_TURN
from cbf_gym.core.certificates import Walls
from cbf_gym.envs.observation import N_HEAD, OBSTACLE_FEATURES
from cbf_gym.envs.vector import UnicycleNavVectorEnv
from oracles.batched_motion import numpy_step
from oracles.sweep import _MAX_PIECES, closest_approach
from oracles.sweep import SWEEP_TOLERANCE as _SWEEP_TOLERANCE

__all__ = ["NumpyVectorEnv", "arc_step", "observe", "pieces_batch", "refine_sweep", "row_min", "swept_min",
           "wrap_angles"]

Float = NDArray[np.float64]
Complex = NDArray[np.complex128]
_TWO_PI = 2.0 * math.pi


def row_min(values: Float) -> Float:
    """Smallest entry of each row of (N, M) ``values`` (``inf`` for M = 0).

    The same as ``values.min(axis=1)``, but reduced over the long axis of a transposed copy: numpy's
    reduction along a short, contiguous axis costs ~20× more at N = 256, M = 5.
    """
    return np.ascontiguousarray(values.T).min(axis=0, initial=math.inf)


def wrap_angles(angle: Float) -> Float:
    """:func:`~cbf_gym.core.dynamics.wrap_angle`, element-wise: to [-π, π) [rad]."""
    return np.remainder(angle + math.pi, _TWO_PI) - math.pi


def arc_step(x: Float, y: Float, th: Float, v: Float, w: Float, dt: float | Float) -> tuple[Float, Float, Float]:
    """:func:`~cbf_gym.core.dynamics.step_exact`, element-wise: the exact zero-order-hold arc.

    Args:
        x: Rear-axle x [m].
        y: Rear-axle y [m].
        th: Heading [rad].
        v: Linear speed [m/s].
        w: Turn rate [rad/s].
        dt: Step length(s) [s].

    Returns:
        ``(x1, y1, th1)``; the heading is not wrapped.
    """
    dth = w * dt
    th1 = th + dth
    turning = np.abs(dth) > _SMALL_TURN
    ratio = v / np.where(turning, w, 1.0)  # [m] the arc's radius where turning (unused elsewhere)
    x_arc = x + ratio * (np.sin(th1) - np.sin(th))
    y_arc = y - ratio * (np.cos(th1) - np.cos(th))
    if turning.all():
        return x_arc, y_arc, th1
    mid = th + 0.5 * dth  # second-order limit of the arc: chord along the mean heading
    vdt = v * dt
    x1 = np.where(turning, x_arc, x + vdt * np.cos(mid))
    y1 = np.where(turning, y_arc, y + vdt * np.sin(mid))
    return x1, y1, th1


def pieces_batch(deviation: Float, tolerance: float) -> NDArray[np.intp]:
    """:func:`~cbf_gym.envs.sweep.pieces_for`, element-wise (at least 1, at most 256 chords)."""
    n = np.minimum(_MAX_PIECES, np.ceil(np.sqrt(deviation / tolerance)))
    return np.where(deviation <= tolerance, 1, n).astype(np.intp)


def _centres(x: Float, y: Float, th: Float, v: Float, w: Float, dt: float, lookahead: float,
             pieces: NDArray[np.intp]) -> Complex:
    """Exact robot centres at τ = k/pieces (k clamped to pieces), shape (R, max pieces + 1) [m]."""
    k = np.minimum(np.arange(int(pieces.max()) + 1)[None, :], pieces[:, None])
    col = (slice(None), None)
    xk, yk, thk = arc_step(x[col], y[col], th[col], v[col], w[col], dt * k / pieces[:, None])
    out = np.empty(k.shape, dtype=np.complex128)
    out.real = xk + lookahead * np.cos(thk)
    out.imag = yk + lookahead * np.sin(thk)
    return out


def refine_sweep(x: Float, y: Float, th: Float, v: Float, w: Float, dt: float, lookahead: float, radius: float,
                 pieces: NDArray[np.intp], z0: Complex | None = None, z1: Complex | None = None,
                 radii: Float | None = None, mask: NDArray[np.bool_] | None = None,
                 normals: Float | None = None, offsets: Float | None = None) -> tuple[Float, Float]:
    """Smallest clearance over one step to obstacles and to walls, the arc cut into per-world ``pieces``.

    :func:`~cbf_gym.envs.sweep.swept_clearance` and :func:`~cbf_gym.envs.sweep.swept_wall_clearance` for R
    worlds at once. A world with fewer pieces than the largest repeats its last sample point: the extra
    chords have zero length and change no minimum, so each world gets exactly its own refinement.

    Args:
        x: Rear-axle x at the step's start, (R,) [m].
        y: Rear-axle y, (R,) [m].
        th: Heading, (R,) [rad].
        v: Linear speed held over the step, (R,) [m/s].
        w: Turn rate, (R,) [rad/s].
        dt: Step [s].
        lookahead: l [m].
        radius: Robot radius [m].
        pieces: Chords per world, (R,).
        z0: Obstacle centres at the step's start, complex (R, M) [m] (``None``: no obstacle result).
        z1: At the step's end, complex (R, M) [m].
        radii: Obstacle radii (R, M) [m].
        mask: Real obstacle rows (R, M).
        normals: Wall normals (W, 2) shared by every world (``None``: no wall result).
        offsets: Wall offsets (W,) [m].

    Returns:
        ``(obstacle_min, wall_min)``, each (R,) [m] (``inf`` where not asked or no rows).
    """
    centres = _centres(x, y, th, v, w, dt, lookahead, pieces)  # (R, P + 1)
    obstacle_min = np.full(x.shape, math.inf)
    wall_min = np.full(x.shape, math.inf)
    if z0 is not None and z1 is not None and radii is not None and mask is not None and z0.shape[1]:
        k = np.minimum(np.arange(centres.shape[1])[None, :], pieces[:, None])
        taus = np.where(k == pieces[:, None], 1.0, k * (1.0 / pieces[:, None]))  # np.linspace's values
        rel = z0[:, None, :] + taus[:, :, None] * (z1 - z0)[:, None, :] - centres[:, :, None]  # (R, P + 1, M)
        dist = closest_approach(rel[:, :-1], rel[:, 1:] - rel[:, :-1]).min(axis=1)
        obstacle_min = np.where(mask, dist - radius - radii, math.inf).min(axis=1)
    if normals is not None and offsets is not None and len(offsets):
        dots = centres.real[:, :, None] * normals[:, 0] + centres.imag[:, :, None] * normals[:, 1]  # (R, P + 1, W)
        wall_min = ((offsets - dots).min(axis=1) - radius).min(axis=1)
    return obstacle_min, wall_min


def swept_min(pose0: tuple[Float, Float, Float], v: Float, w: Float, dt: float, lookahead: float, radius: float,
              rel0: Complex, centre0: Complex, rel1: Complex, z1: Complex, rsum: Float, radii: Float,
              mask: NDArray[np.bool_], wall0: Float, wall1: Float, walls: Walls | None,
              skip: NDArray[np.bool_]) -> Float:
    """Smallest clearance to any obstacle or wall during the step just taken, per world [m].

    The single env's rule (``UnicycleNavEnv._simulate``), batched: closest approach on the chords of the
    relative motion; where that leaves contact undecided while turning (|clearance| below the arc's
    deviation from its chord), the arc is refined (:func:`refine_sweep`) for obstacles and walls.

    Args:
        pose0: Rear-axle (x, y, θ) at the step's start, each (N,) [m, m, rad].
        v: Linear speed held over the step, (N,) [m/s].
        w: Turn rate, (N,) [rad/s].
        dt: Step [s].
        lookahead: l [m].
        radius: Robot radius [m].
        rel0: Obstacle centres relative to the robot centre at the step's start, complex (N, M) [m].
        centre0: Robot centre at the step's start, complex (N,) [m].
        rel1: Relative centres at the step's end, complex (N, M) [m].
        z1: Obstacle centres at the step's end, complex (N, M) [m].
        rsum: Centre distance at contact, (N, M) [m] (−inf on padding).
        radii: Obstacle radii (N, M) [m].
        mask: Real obstacle rows (N, M).
        wall0: Wall clearance at the step's start, (N,) [m].
        wall1: At the step's end, (N,) [m].
        walls: The walls shared by every world, or ``None``.
        skip: Worlds not to refine (reset in this step: their sweep is discarded).

    Returns:
        (N,) [m]; ``inf`` with neither obstacles nor walls.
    """
    x0, y0, th0 = pose0
    deviation = np.hypot(v, lookahead * w) * dt * np.abs(w * dt) / 8.0
    best = row_min(closest_approach(rel0, rel1 - rel0) - rsum)
    wall_best = np.minimum(wall0, wall1)
    refine_obs = (np.abs(best) < deviation) & ~skip  # contact undecided on chords while turning
    refine_wall = (np.abs(wall_best) < deviation) & ~skip & (walls is not None)
    rows = np.flatnonzero(refine_obs | refine_wall)
    if rows.size:
        obs_min, wall_min = refine_sweep(
            x0[rows], y0[rows], th0[rows], v[rows], w[rows], dt, lookahead, radius,
            pieces_batch(deviation[rows], _SWEEP_TOLERANCE), rel0[rows] + centre0[rows, None], z1[rows],
            radii[rows], mask[rows], None if walls is None else walls.normals,
            None if walls is None else walls.offsets)
        best[rows] = np.where(refine_obs[rows], obs_min, best[rows])
        wall_best[rows] = np.where(refine_wall[rows], wall_min, wall_best[rows])
    return np.minimum(best, wall_best)


def observe(out: NDArray[np.float32], rel_x: Float, rel_y: Float, dth: Float, normalised: Float, c: Float, s: Float,
            walls4: Float, rel: Complex, vz: Complex, radius_mask: Complex, order: NDArray[np.intp],
            real: NDArray[np.bool_] | None, low: NDArray[np.float32], high: NDArray[np.float32]) -> NDArray[np.float32]:
    """Write N flat observations into ``out`` (N, 11 + 6·K) float32 and clip them to [low, high].

    Args:
        out: The observation buffer, written in place and returned.
        rel_x: Goal offset x in the robot frame, (N,) [m].
        rel_y: Goal offset y in the robot frame, (N,) [m].
        dth: Heading error, (N,) [rad].
        normalised: Previous normalised action, (N, 2).
        c: cos θ, (N,).
        s: sin θ, (N,).
        walls4: Wall clearances (N, 4) [m].
        rel: Obstacle centres relative to the robot centre, complex (N, M) [m].
        vz: Obstacle velocities, complex (N, M) [m/s].
        radius_mask: Radius [m] + 1j·mask per obstacle, complex (N, M).
        order: The obstacles to show, nearest first, (N, k), k = min(K, M).
        real: Which ``order`` entries are real obstacles (N, k), or ``None`` when all are (padding: zeros).
        low: Lower bounds (11 + 6·K,).
        high: Upper bounds (11 + 6·K,).
    """
    out[:, 0], out[:, 1], out[:, 2] = rel_x, rel_y, dth
    out[:, 3:5] = normalised
    out[:, 5], out[:, 6] = c, s
    out[:, 7:N_HEAD] = walls4
    n, k = order.shape
    if k:
        frame = np.empty(n * k, dtype=np.complex128)  # rotation into the robot frame, one per shown obstacle
        frame.real, frame.imag = np.repeat(c, k), -np.repeat(s, k)
        flat = (order + np.arange(0, n * rel.shape[1], rel.shape[1])[:, None]).reshape(-1)
        near = np.empty((n * k, 3), dtype=np.complex128)
        near[:, 0] = rel.reshape(-1).take(flat) * frame  # position and velocity into the robot frame
        near[:, 1] = vz.reshape(-1).take(flat) * frame
        near[:, 2] = radius_mask.reshape(-1).take(flat)
        if real is not None:
            near[~real.reshape(-1)] = 0.0
        out[:, N_HEAD:N_HEAD + OBSTACLE_FEATURES * k] = near.view(np.float64).reshape(n, OBSTACLE_FEATURES * k)
    np.minimum(out, high, out=out)
    np.maximum(out, low, out=out)
    return out


class NumpyVectorEnv(UnicycleNavVectorEnv):
    """The vector env stepped by the numpy functions above (and :func:`numpy_step` for the obstacles)."""

    def _arc(self, v: Float, w: Float) -> None:
        x0, y0, th0 = self.pose.T
        x1, y1, th1 = arc_step(x0, y0, th0, v, w, self._dt)
        self.pose[:, 0], self.pose[:, 1], self.pose[:, 2] = x1, y1, wrap_angles(th1)

    def _advance(self) -> None:
        numpy_step(self._motion)

    def _geometry_swept(self, start: tuple | None) -> Float:
        x, y, th = self.pose.T
        m = self._motion
        self._cos, self._sin = c, s = np.cos(th), np.sin(th)
        centre = np.empty(x.shape, dtype=np.complex128)
        centre.real, centre.imag = x + self._l * c, y + self._l * s
        self._centre = centre
        self._rel = rel = m.z - centre[:, None]  # [m] obstacle centres relative to the robot centre
        self._clearance = np.abs(rel) - self._rsum  # inf on padding
        self._distance = np.hypot(self.goal[:, 0] - x, self.goal[:, 1] - y)
        if self._box is not None:
            x0, x1, y0, y1 = self._box
            cx, cy, r = centre.real, centre.imag, self._r
            self._walls4 = walls4 = np.empty((self.num_envs, 4))
            walls4[:, 0], walls4[:, 1], walls4[:, 2], walls4[:, 3] = a, b, c_, d = (
                x1 - cx - r, cx - x0 - r, y1 - cy - r, cy - y0 - r)
            self._wall_clearance = np.minimum(np.minimum(a, b), np.minimum(c_, d))
        else:
            self._walls4 = np.full((self.num_envs, 4), self.layout.distance)
            self._wall_clearance = np.full(self.num_envs, math.inf)
        if start is None:
            return self._wall_clearance
        pose0, v, w, rel0, centre0, wall0, skip = start
        if rel0.shape != rel.shape:  # the obstacle arrays grew at a reset: new columns are padding
            rel0 = np.pad(rel0, ((0, 0), (0, rel.shape[1] - rel0.shape[1])))
        return swept_min(tuple(pose0.T), v, w, self._dt, self._l, self._r, rel0, centre0, rel, m.z, self._rsum,
                         m.radii, m.mask, wall0, self._wall_clearance, self._walls, skip)

    def _observation(self) -> NDArray[np.float32]:
        m = self._motion
        k = min(self.layout.k, m.m)
        x, y, th = self.pose.T
        c, s = self._cos, self._sin
        dx, dy = self.goal[:, 0] - x, self.goal[:, 1] - y
        order = np.argsort(self._clearance, axis=1, kind="stable")[:, :k]  # nearest first; padding (inf) last
        real = np.take_along_axis(m.mask, order, axis=1) if not m.mask.all() else None
        observe(self._obs, c * dx + s * dy, c * dy - s * dx, wrap_angles(self.goal[:, 2] - th), self.normalised,
                c, s, self._walls4, self._rel, m.vz, m.radii + 1j * m.mask, order, real, self._low, self._high)
        return self._obs.copy()
