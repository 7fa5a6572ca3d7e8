"""Oracle: the sampled-motion rule of N worlds in numpy (the former ``BatchedMotion.step``), vectorised over obstacles.

The production step is the compiled :func:`cbf_gym.world.motion_compiled.motion_kernel`; this copy, written with
numpy masks over the due obstacles, checks it (and both are checked against
:class:`~cbf_gym.world.obstacles.ObstacleSet`, the scalar rule). It works on a
:class:`~cbf_gym.world.batched_motion.BatchedMotion`'s arrays through their flat views.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cbf_gym.world.batched_motion import BOUNCING, LOOP, PINGPONG, STOP, BatchedMotion
from cbf_gym.world.motion_compiled import AT_EVENT, EVENT_GUARD

__all__ = ["numpy_step"]

Index = NDArray[np.intp]


def _complex(re: NDArray[np.float64], im: NDArray[np.float64]) -> NDArray[np.complex128]:
    out = np.empty(np.shape(re), dtype=np.complex128)
    out.real, out.imag = re, im
    return out


def numpy_step(mo: BatchedMotion) -> None:
    """Advance every world by ``dt``: straight lines at the held velocities, then the due events."""
    dt = mo.dt
    mo.z += mo.vz * dt
    mo.clock += dt
    due = np.flatnonzero(mo.due <= mo.clock[:, None])
    if due.size:
        _update(mo, due, dt)


def _update(mo: BatchedMotion, f: Index, dt: float) -> None:
    """For each due obstacle (flat index ``f``): land on its event point and apply the event if pending; plan."""
    pend = f[mo._f_pending[f]]
    if pend.size:
        mo._f_z[pend] = mo._f_target[pend]  # exact, free of the z += vz·dt rounding
        mo._f_pending[pend] = False
        _apply_event(mo, pend)
    bounce = mo._f_kind[f] == BOUNCING
    if bounce.all():
        _plan_bouncing(mo, f, dt)
    elif not bounce.any():
        _plan_waypoints(mo, f, dt)
    else:
        _plan_bouncing(mo, f[bounce], dt)
        _plan_waypoints(mo, f[~bounce], dt)


def _apply_event(mo: BatchedMotion, f: Index) -> None:
    """Waypoint events: turn onto the next segment, reverse, or stop (a bounce reflects in its plan)."""
    kind = mo._f_kind[f]
    path = kind != BOUNCING
    if not path.all():
        f, kind = f[path], kind[path]
        if not f.size:
            return
    k, sign = mo._f_seg[f], mo._f_sign[f]
    last = k == mo._f_n_points[f] - 2
    back = sign < 0
    if kind.min() == kind.max() and kind[0] == LOOP and not back.any():  # the common case: loops only
        mo._f_seg[f] = np.where(last, 0, k + 1)
        return
    stop, pingpong = kind == STOP, kind == PINGPONG
    turn = pingpong & ~back & last  # reverse at the end
    home = pingpong & back & (k == 0)  # reverse at the start
    new_k = np.where((kind == LOOP) & last, 0, np.where(back, k - 1, k + 1))
    mo._f_seg[f] = np.where((stop & last) | turn | home, k, new_k)
    mo._f_stopped[f] |= stop & last
    mo._f_sign[f] = np.where(turn, -1, np.where(home, 1, sign))


def _hold(mo: BatchedMotion, f: Index, p: NDArray[np.complex128], dt: float, distance: NDArray[np.float64],
          target: NDArray[np.complex128], velocity: NDArray[np.complex128]) -> None:
    """Set the velocity held over the coming step and the due time (``EventBatch._hold``, batched)."""
    speed, clock = mo._f_speed[f], mo.clock[f // mo.m]
    event = distance <= speed * dt + AT_EVENT  # the event falls in this step: land on it at the end
    mo._f_pending[f] = event
    d = target - p
    with np.errstate(invalid="ignore", divide="ignore"):
        mo._f_vz[f] = np.where(event, _complex(d.real / dt, d.imag / dt), velocity)
        later = clock + (distance - AT_EVENT) / speed - dt - EVENT_GUARD  # inf where no event ahead
    mo._f_target[f] = target  # read only while pending
    mo._f_due[f] = np.where(event, clock + dt - EVENT_GUARD, later)


def _plan_bouncing(mo: BatchedMotion, f: Index, dt: float) -> None:
    """``BouncingBatch._plan_one`` for every flat index ``f`` at once."""
    p = mo._f_z[f]
    x, y = p.real, p.imag
    v = mo._f_nominal[f]
    vx, vy = v.real.copy(), v.imag.copy()
    x_lo, x_hi, y_lo, y_hi = mo._f_box[f].T
    # On a wall and moving out of the box: the (landed) event, reflect now.
    flip_x = ((vx > 0.0) & (x >= x_hi - AT_EVENT)) | ((vx < 0.0) & (x <= x_lo + AT_EVENT))
    flip_y = ((vy > 0.0) & (y >= y_hi - AT_EVENT)) | ((vy < 0.0) & (y <= y_lo + AT_EVENT))
    vx[flip_x], vy[flip_y] = -vx[flip_x], -vy[flip_y]
    v = _complex(vx, vy)
    mo._f_nominal[f] = v
    with np.errstate(invalid="ignore", divide="ignore"):
        tx = np.where(vx > 0.0, (x_hi - x) / vx, np.where(vx < 0.0, (x_lo - x) / vx, math.inf))
        ty = np.where(vy > 0.0, (y_hi - y) / vy, np.where(vy < 0.0, (y_lo - y) / vy, math.inf))
        t = np.minimum(tx, ty)  # [s] to the next wall contact at the nominal speed
        finite = t < math.inf
        xt, yt = x + vx * t, y + vy * t
    # The contact point: the touching component(s) exactly on the wall, the other inside the box.
    xt = np.where((vx > 0.0) & (xt >= x_hi - AT_EVENT), x_hi,
                  np.where((vx < 0.0) & (xt <= x_lo + AT_EVENT), x_lo, np.minimum(np.maximum(xt, x_lo), x_hi)))
    yt = np.where((vy > 0.0) & (yt >= y_hi - AT_EVENT), y_hi,
                  np.where((vy < 0.0) & (yt <= y_lo + AT_EVENT), y_lo, np.minimum(np.maximum(yt, y_lo), y_hi)))
    target = np.where(finite, _complex(xt, yt), p)
    distance = np.where(finite, mo._f_speed[f] * t, math.inf)
    _hold(mo, f, p, dt, distance, target, v)


def _plan_waypoints(mo: BatchedMotion, f: Index, dt: float) -> None:
    """``WaypointsBatch._plan_one`` for every flat index ``f`` at once (on a waypoint already: take it now)."""
    p = mo._f_z[f]
    k, forward = mo._f_seg[f], mo._f_sign[f] > 0
    target = mo._f_points[f, k + forward]  # the next waypoint: the segment's end, or its start going back
    distance = np.abs(target - p)
    at = (distance <= AT_EVENT) & ~mo._f_stopped[f]
    if at.any():  # standing on the next waypoint already (rare): take it, look again, as often as needed
        p, target, distance = p.copy(), target.copy(), distance.copy()
        active = np.flatnonzero(at)
        for _ in range(mo.p):
            fa = f[active]
            p[active] = target[active]
            mo._f_z[fa] = target[active]
            _apply_event(mo, fa)
            moving = ~mo._f_stopped[fa]
            active, fa = active[moving], fa[moving]
            k = mo._f_seg[fa]
            target[active] = tgt = mo._f_points[fa, k + (mo._f_sign[fa] > 0)]
            distance[active] = d = np.abs(tgt - p[active])
            active = active[d <= AT_EVENT]
            if not active.size:
                break
        k, forward = mo._f_seg[f], mo._f_sign[f] > 0
    seg_v = mo._f_seg_velocity[f, k]
    velocity = np.where(forward, seg_v, -seg_v)
    stopped = mo._f_stopped[f]
    if stopped.any():
        velocity = np.where(stopped, 0j, velocity)
        distance = np.where(stopped, math.inf, distance)
        target = np.where(stopped, p, target)
    _hold(mo, f, p, dt, distance, target, velocity)
