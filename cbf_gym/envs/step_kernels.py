"""One env step as compiled loops over N worlds (numba): the only implementation, single env (N = 1) and vector env.

Both :class:`~cbf_gym.envs.unicycle_nav.UnicycleNavEnv` (through :class:`~cbf_gym.envs.world.World`, N = 1)
and :class:`~cbf_gym.envs.vector.UnicycleNavVectorEnv` step with these kernels, through :class:`StepKernels`;
obstacle motion is :mod:`cbf_gym.world.motion_compiled` (vector env) or the set's own rule (single env). The
numpy forms of the same formulas are the tests' oracles (``tests/oracles/sweep.py``, ``tests/oracles/vector_env.py``).

* :func:`arc_kernel` — the exact zero-order-hold arc (:func:`~cbf_gym.control.plan_geometry.arc`) and the
  heading wrap, in place;
* :func:`geometry_kernel` — centre, relative obstacle positions, clearances, goal distance, wall clearances,
  and, when asked, the chord part of the **during-step sweep**;
* :func:`refine_kernel` — the sweep refined on the true arc, for the rare worlds the chords leave undecided;
* :func:`observe_kernel` — the flat observation, the k nearest obstacles chosen in the order of a stable
  sort of the clearances (ties: the lower obstacle index first; padding, at ``inf``, last).

**The during-step sweep.** Over one zero-order-hold step the robot centre (``l`` ahead of the rear axle)
follows a circular arc and each obstacle moves on the straight chord from its position at the step's start
to its position at the step's end. That chord is the obstacle's true path for every built-in motion model
(motion is sampled at the control rate, :mod:`cbf_gym.world.obstacles`: bounces, corners and stops happen
only at step boundaries; a user-defined model that changes velocity inside a step is seen on its chord).
Relative to the robot, each obstacle then sweeps a curve whose distance to the origin is minimised in
closed form on chords (closest approach of linear relative motion, so a fast pass-through is never missed).
The centre's arc strays from its chord by at most ``L·|Δθ|/8`` (L the arc length); where the chord minimum
is within that deviation of contact, :func:`refine_kernel` cuts the arc into ``pieces`` exact sample
points, error at most ``deviation / pieces²`` (≤ :data:`SWEEP_TOLERANCE`). Walls: the same, at sample points.

The first call in a fresh environment compiles (seconds, then cached on disk next to this file).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cbf_gym.control.plan_geometry import arc
from cbf_gym.core.certificates import Walls
from cbf_gym.envs.observation import N_HEAD

__all__ = ["MAX_PIECES", "SWEEP_TOLERANCE", "StepKernels", "arc_kernel", "geometry_kernel", "observe_kernel",
           "refine_kernel"]

F64 = NDArray[np.float64]
C128 = NDArray[np.complex128]
SWEEP_TOLERANCE = 1e-5  # [m] accuracy of the refined during-step clearance near contact
MAX_PIECES = 256  # most chords of a refined arc
TINY = 1e-300  # keeps −(a·b)/|b|² finite (0) when an obstacle does not move relative to the robot
_PI = math.pi
_TWO_PI = 2.0 * math.pi


@njit(cache=True, nogil=True, error_model="numpy")
def _wrap(angle: float) -> float:
    """``np.remainder(angle + π, 2π) − π`` (Python's float modulo, as numpy's) [rad]."""
    return (angle + _PI) % _TWO_PI - _PI


@njit(cache=True, nogil=True, error_model="numpy")
def arc_kernel(pose: F64, v: F64, w: F64, dt: float) -> None:
    """Advance rear-axle poses (N, 3) in place by the exact arc of (v, ω) over ``dt``; headings wrapped."""
    for e in range(pose.shape[0]):
        x1, y1, th1 = arc(pose[e, 0], pose[e, 1], pose[e, 2], v[e], w[e], dt)
        pose[e, 0], pose[e, 1], pose[e, 2] = x1, y1, _wrap(th1)


@njit(cache=True, nogil=True, error_model="numpy")
def geometry_kernel(pose: F64, goal: F64, z: C128, rsum: F64, lookahead: float, radius: float, box: F64,
                    far: float, cos: F64, sin: F64, centre: C128, rel: C128, clearance: F64, distance: F64,
                    walls4: F64, wall_clearance: F64, sweep: bool, rel0: C128, wall0: F64, v: F64, w: F64,
                    dt: float, skip: NDArray[np.bool_], best: F64, wall_best: F64, deviation: F64,
                    refine: NDArray[np.int8], swept: F64) -> int:
    """Centre, relative obstacles, clearances, goal and wall distances; with ``sweep``, the step's chord sweep.

    Outputs ``cos`` … ``wall_clearance`` are written for all worlds; with ``sweep``, also the chord minima
    ``best`` (obstacles, ``inf`` with none), each obstacle's own ``swept`` (N, M), and ``wall_best``, the arcs'
    ``deviation`` and ``refine``
    (bit 1: obstacles undecided, bit 2: walls; never for ``skip`` worlds). ``box`` is the arena
    (x_lo, x_hi, y_lo, y_hi) [m], or empty (no walls: ``walls4`` = ``far``, wall clearances ``inf``).

    Returns:
        The number of worlds flagged for refinement (0 without ``sweep``).
    """
    n, m = rsum.shape
    walled = box.shape[0] == 4
    flagged = 0
    for e in range(n):
        x, y, th = pose[e, 0], pose[e, 1], pose[e, 2]
        c, s = math.cos(th), math.sin(th)
        cos[e], sin[e] = c, s
        cx, cy = x + lookahead * c, y + lookahead * s
        centre[e] = complex(cx, cy)
        distance[e] = math.hypot(goal[e, 0] - x, goal[e, 1] - y)
        obs_min = math.inf
        for j in range(m):
            q = z[e, j]
            rx, ry = q.real - cx, q.imag - cy
            rel[e, j] = complex(rx, ry)
            clearance[e, j] = math.hypot(rx, ry) - rsum[e, j]
            if sweep:
                a = rel0[e, j]
                ar, ai = a.real, a.imag
                br, bi = rx - ar, ry - ai
                ab = ar * br - (-ai) * bi
                bb = br * br - (-bi) * bi
                tau = min(max(-ab / (bb + TINY), 0.0), 1.0)
                gx, gy = ar + tau * br, ai + tau * bi
                gap = math.sqrt(gx * gx + gy * gy) - rsum[e, j]
                swept[e, j] = gap
                if gap < obs_min:
                    obs_min = gap
        if walled:
            a0 = box[1] - cx - radius
            a1 = cx - box[0] - radius
            a2 = box[3] - cy - radius
            a3 = cy - box[2] - radius
            walls4[e, 0], walls4[e, 1], walls4[e, 2], walls4[e, 3] = a0, a1, a2, a3
            wall_clearance[e] = min(min(a0, a1), min(a2, a3))
        else:
            walls4[e, 0], walls4[e, 1], walls4[e, 2], walls4[e, 3] = far, far, far, far
            wall_clearance[e] = math.inf
        if sweep:
            we = w[e]
            dev = math.hypot(v[e], lookahead * we) * dt * abs(we * dt) / 8.0
            wb = min(wall0[e], wall_clearance[e])
            best[e], wall_best[e], deviation[e] = obs_min, wb, dev
            flag = 0
            if not skip[e]:
                if abs(obs_min) < dev:
                    flag |= 1
                if walled and abs(wb) < dev:
                    flag |= 2
            refine[e] = flag
            if flag:
                flagged += 1
    return flagged


@njit(cache=True, nogil=True, error_model="numpy")
def observe_kernel(out: NDArray[np.float32], pose: F64, goal: F64, normalised: F64, cos: F64, sin: F64,
                   walls4: F64, rel: C128, vz: C128, radii: F64, mask: NDArray[np.bool_], clearance: F64, k: int,
                   low: NDArray[np.float32], high: NDArray[np.float32], order: NDArray[np.int64]) -> None:
    """The flat observations (N, 11 + 6·K) float32 (layout: :mod:`cbf_gym.envs.observation`), clipped.

    The ``k`` shown obstacles are the first ``k`` of a stable ascending sort of each world's ``clearance``
    (as ``np.argsort(kind="stable")``); a shown padding row (mask False) is zeros. ``order`` is scratch (M,).
    """
    n, m = clearance.shape
    width = out.shape[1]
    for e in range(n):
        x, y, th = pose[e, 0], pose[e, 1], pose[e, 2]
        c, s = cos[e], sin[e]
        dx, dy = goal[e, 0] - x, goal[e, 1] - y
        row = out[e]
        row[0] = c * dx + s * dy
        row[1] = c * dy - s * dx
        row[2] = _wrap(goal[e, 2] - th)
        row[3], row[4] = normalised[e, 0], normalised[e, 1]
        row[5], row[6] = c, s
        for q in range(4):
            row[7 + q] = walls4[e, q]
        for j in range(m):  # stable insertion sort of the indices by clearance
            value = clearance[e, j]
            i = j
            while i > 0 and clearance[e, order[i - 1]] > value:
                order[i] = order[i - 1]
                i -= 1
            order[i] = j
        ns = -s
        for q in range(k):
            j = order[q]
            base = N_HEAD + 6 * q
            if mask[e, j]:
                p, u = rel[e, j], vz[e, j]
                row[base] = p.real * c - p.imag * ns
                row[base + 1] = p.real * ns + p.imag * c
                row[base + 2] = u.real * c - u.imag * ns
                row[base + 3] = u.real * ns + u.imag * c
                row[base + 4] = radii[e, j]
                row[base + 5] = 1.0
            else:
                for t in range(6):
                    row[base + t] = 0.0
        for t in range(width):
            val = row[t]
            if val > high[t]:
                val = high[t]
            if val < low[t]:
                val = low[t]
            row[t] = val


@njit(cache=True, nogil=True, error_model="numpy")
def refine_kernel(rows: NDArray[np.intp], refine: NDArray[np.int8], pose0: F64, v: F64, w: F64, dt: float,
                  lookahead: float, radius: float, deviation: F64, z0: C128, z1: C128, radii: F64,
                  mask: NDArray[np.bool_], normals: F64, offsets: F64, best: F64, wall_best: F64,
                  swept: F64) -> None:
    """The arc cut into exact sample points where the chord sweep left contact undecided (``refine`` bits).

    For world ``e`` in ``rows``: ``pieces`` = ⌈√(deviation / :data:`SWEEP_TOLERANCE`)⌉ (1 to
    :data:`MAX_PIECES`) chords of the centre's true arc, each obstacle on its chord from ``z0`` to ``z1``
    (sampled motion), closest approach per chord; walls at the sample points (a wall's clearance is linear in
    the centre). Overwrites ``best`` (bit 1; each obstacle's ``swept`` too) and ``wall_best`` (bit 2) with the
    refined minima [m].
    """
    m = z0.shape[1]
    for e in rows:
        dev = deviation[e]
        pieces = 1 if dev <= SWEEP_TOLERANCE else min(MAX_PIECES, math.ceil(math.sqrt(dev / SWEEP_TOLERANCE)))
        x, y, th, ve, we = pose0[e, 0], pose0[e, 1], pose0[e, 2], v[e], w[e]
        obs_min, wall_min = math.inf, math.inf
        px, py = 0.0, 0.0
        if refine[e] & 1:
            for j in range(m):
                swept[e, j] = math.inf
        for k in range(pieces + 1):
            if k:
                xk, yk, thk = arc(x, y, th, ve, we, dt * k / pieces)
            else:
                xk, yk, thk = x, y, th
            cx, cy = xk + lookahead * math.cos(thk), yk + lookahead * math.sin(thk)
            if refine[e] & 2:
                for q in range(offsets.shape[0]):
                    gap = offsets[q] - (cx * normals[q, 0] + cy * normals[q, 1]) - radius
                    if gap < wall_min:
                        wall_min = gap
            if refine[e] & 1 and k:
                t0, t1 = (k - 1) / pieces, 1.0 if k == pieces else k / pieces
                for j in range(m):
                    if not mask[e, j]:
                        continue
                    d = z1[e, j] - z0[e, j]
                    ar = z0[e, j].real + t0 * d.real - px
                    ai = z0[e, j].imag + t0 * d.imag - py
                    br = z0[e, j].real + t1 * d.real - cx - ar
                    bi = z0[e, j].imag + t1 * d.imag - cy - ai
                    tau = min(max(-(ar * br + ai * bi) / (br * br + bi * bi + TINY), 0.0), 1.0)
                    gap = math.hypot(ar + tau * br, ai + tau * bi) - radius - radii[e, j]
                    if gap < swept[e, j]:
                        swept[e, j] = gap
                    if gap < obs_min:
                        obs_min = gap
            px, py = cx, cy
        if refine[e] & 1:
            best[e] = obs_min
        if refine[e] & 2:
            wall_best[e] = wall_min


class Geometry:
    """One step's geometry buffers for N worlds and M obstacle rows (written by :func:`geometry_kernel`)."""

    __slots__ = ("best", "centre", "clearance", "cos", "deviation", "distance", "refine", "rel", "sin",
                 "skip", "swept", "wall_best", "wall_clearance", "walls4")

    def __init__(self, n: int, m: int) -> None:
        for name in ("cos", "sin", "distance", "wall_clearance", "best", "wall_best", "deviation"):
            setattr(self, name, np.zeros(n))
        self.centre = np.zeros(n, dtype=np.complex128)
        self.rel = np.zeros((n, m), dtype=np.complex128)
        self.clearance = np.zeros((n, m))
        self.swept = np.zeros((n, m))  # each obstacle's clearance during the last step [m]
        self.walls4 = np.zeros((n, 4))
        self.refine = np.zeros(n, dtype=np.int8)
        self.skip = np.ones(n, dtype=bool)


class StepKernels:
    """One env's calls of the kernels above, with their buffers (the geometry double-buffered).

    Args:
        dt: Control period [s].
        lookahead: l [m].
        radius: Robot radius [m].
        box: The arena (x_lo, x_hi, y_lo, y_hi) [m], or ``None``.
        far: The observation's wall clearance without walls [m].
        walls: The arena's walls (for the refined sweep), or ``None``.
    """

    def __init__(self, dt: float, lookahead: float, radius: float, box: tuple[float, ...] | None, far: float,
                 walls: Walls | None) -> None:
        self.dt, self.lookahead, self.radius, self.far = dt, lookahead, radius, far
        self.box = np.zeros(0) if box is None else np.array(box, dtype=np.float64)
        self.normals = np.zeros((0, 2)) if walls is None else np.ascontiguousarray(walls.normals, dtype=np.float64)
        self.offsets = np.zeros(0) if walls is None else np.ascontiguousarray(walls.offsets, dtype=np.float64)
        self.buffers: list[Geometry] = []  # this step's geometry, the last step's
        self.order = np.zeros(1, dtype=np.int64)  # the observation's scratch

    def arc(self, pose: F64, v: F64, w: F64) -> None:
        """:func:`arc_kernel` over ``dt``."""
        arc_kernel(pose, v, w, self.dt)

    def geometry(self, pose: F64, goal: F64, z: C128, rsum: F64, radii: F64, mask: NDArray[np.bool_],
                 start: tuple[Any, ...] | None) -> tuple[Geometry, F64]:
        """:func:`geometry_kernel` into fresh buffers; with ``start``, the step's sweep, refined where undecided.

        Args:
            pose: Rear-axle poses now (N, 3).
            goal: Goals (N, 3).
            z: Obstacle centres now, complex (N, M) [m].
            rsum: Centre distances at contact (N, M) [m] (−inf on padding).
            radii: Obstacle radii (N, M) [m].
            mask: Real obstacle rows (N, M).
            start: ``None``, or the step's start ``(pose0 (N, 3), v, w, rel0, centre0, wall0, skip)``.

        Returns:
            The buffers (valid until the next call but one) and the swept clearance (N,) [m] (with ``start``).
        """
        n, m = rsum.shape
        if len(self.buffers) != 2 or self.buffers[0].rel.shape != (n, m):
            self.buffers = [Geometry(n, m), Geometry(n, m)]
        g = self.buffers[1]  # this step's; the other holds the last step's (rel0, wall0 may be in it)
        self.buffers[0], self.buffers[1] = g, self.buffers[0]
        if start is None:
            pose0, v, w, rel0, centre0, wall0, skip = pose, g.best, g.best, g.rel, None, g.best, g.skip
        else:
            pose0, v, w, rel0, centre0, wall0, skip = start
            if rel0.shape != (n, m):  # the obstacle arrays grew at a reset: new columns are padding
                rel0 = np.pad(rel0, ((0, 0), (0, m - rel0.shape[1])))
        flagged = geometry_kernel(pose, goal, z, rsum, self.lookahead, self.radius, self.box, self.far,
                                  g.cos, g.sin, g.centre, g.rel, g.clearance, g.distance, g.walls4, g.wall_clearance,
                                  start is not None, rel0, wall0, v, w, self.dt, skip, g.best, g.wall_best,
                                  g.deviation, g.refine, g.swept)
        if start is None:
            return g, g.best
        best, wall_best = g.best.copy(), g.wall_best
        if flagged:  # contact undecided on chords while turning: refine on the arc (rare)
            refine_kernel(np.flatnonzero(g.refine), g.refine, pose0, v, w, self.dt, self.lookahead, self.radius,
                          g.deviation, rel0 + centre0[:, None], z, radii, mask, self.normals, self.offsets, best,
                          wall_best, g.swept)
        np.minimum(best, wall_best, out=best)
        return g, best

    def observe(self, out: NDArray[np.float32], pose: F64, goal: F64, normalised: F64, vz: C128, radii: F64,
                mask: NDArray[np.bool_], k: int, low: NDArray[np.float32], high: NDArray[np.float32]) -> None:
        """:func:`observe_kernel` from the last :meth:`geometry` into ``out``."""
        m = vz.shape[1]
        if self.order.shape[0] < m:
            self.order = np.zeros(m, dtype=np.int64)
        g = self.buffers[0]
        observe_kernel(out, pose, goal, normalised, g.cos, g.sin, g.walls4, g.rel, vz, radii, mask, g.clearance, k,
                       low, high, self.order)
