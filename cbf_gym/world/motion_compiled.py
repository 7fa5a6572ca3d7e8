"""Obstacle motion of N worlds as one compiled loop (numba): the one implementation of the sampled-motion rule.

**Sampled motion.** Every obstacle holds one velocity over each step of length dt and changes it only at step
boundaries: during a step starting at t0 it moves exactly ``z(t0 + τ) = z(t0) + ż(t0)·τ``, τ ∈ [0, dt], where ż(t0)
is the velocity reported at the step's start. A model's *events* (a bouncing disc touching a wall, a waypoint corner,
a ping-pong reversal, the end of a stopping path) therefore never fall inside a step: when the path distance d to the
next event is at most ``speed·dt`` (plus :data:`AT_EVENT`), that step's velocity is shortened, same direction, to
speed ``d/dt``, so that the obstacle lands *exactly* on the event point at the step's end; there the event is applied
(the velocity component normal to the wall reflected, the next segment's direction taken, or the obstacle stopped)
and the next step uses the new velocity. An obstacle never leaves its path or box. This is what a safety filter's
time-varying CBF assumes (∂h/∂t = −2Δ·ż with ż held over the step).

:func:`motion_kernel` applies it to the padded (N, M) arrays of a :class:`~cbf_gym.world.motion_rows.MotionRows`:
a step (``z += vz·dt``, then the events and next plans of the obstacles whose due time has come), the plan after a
reset or for a new dt, or the due events alone. The native vector env (N worlds) and the single env's
:class:`~cbf_gym.world.obstacles.ObstacleSet` (N = 1) both step built-in motion here; the horizon layer's prediction
shares :func:`wall_contact`. The numpy forms of the rule are the tests' oracles (``tests/oracles/batched_motion.py``,
vectorised; ``tests/oracles/sampled_motion.py``, scalar, as first written).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["ADVANCE", "AT_EVENT", "BOUNCING", "EVENTS", "EVENT_GUARD", "LOOP", "PASSIVE", "PINGPONG", "PLAN", "STOP",
           "motion_kernel", "wall_contact"]

PASSIVE, BOUNCING, LOOP, PINGPONG, STOP = 0, 1, 2, 3, 4  # motion kinds (PASSIVE: no events, padding too)
EVENT_GUARD = 1e-9  # [s] an obstacle is updated this much before its due time (absorbs the clock's rounding)
AT_EVENT = 1e-9  # [m] an obstacle this close to its next event point takes it at the coming step's end

F64 = NDArray[np.float64]
C128 = NDArray[np.complex128]


@njit(cache=True, nogil=True, inline="always")
def _clamp_contact(q: float, vq: float, lo: float, hi: float) -> float:
    """One coordinate of a box contact point: on the wall it moves toward (within AT_EVENT), else inside the box."""
    if vq > 0.0 and q >= hi - AT_EVENT:
        return hi
    if vq < 0.0 and q <= lo + AT_EVENT:
        return lo
    return min(max(q, lo), hi)


@njit(cache=True, nogil=True, inline="always")
def wall_contact(x: float, y: float, vx: float, vy: float, x_lo: float, x_hi: float, y_lo: float,
                 y_hi: float) -> tuple[float, float, float]:
    """When and where a centre at (x, y) moving at (vx, vy) next touches its box (x_lo, x_hi, y_lo, y_hi).

    The bouncing rule's event, shared by the env's motion (:func:`motion_kernel`) and the layer's prediction
    (:mod:`cbf_gym.control.predict`).

    Returns:
        ``(t [s], x_t [m], y_t [m])``: the time to contact (``inf`` when never), and the contact point, the touching
        component(s) exactly on the wall, the other inside the box (``(x, y)`` when never).
    """
    tx = (x_hi - x) / vx if vx > 0.0 else ((x_lo - x) / vx if vx < 0.0 else math.inf)
    ty = (y_hi - y) / vy if vy > 0.0 else ((y_lo - y) / vy if vy < 0.0 else math.inf)
    t = min(tx, ty)
    if t == math.inf:
        return t, x, y
    return t, _clamp_contact(x + vx * t, vx, x_lo, x_hi), _clamp_contact(y + vy * t, vy, y_lo, y_hi)


@njit(cache=True, nogil=True, error_model="numpy")
def _hold(e: int, j: int, p: complex, clock: float, dt: float, distance: float, target: complex, velocity: complex,
          vz: C128, due: F64, pending: NDArray[np.bool_], targets: C128, speed: F64) -> None:
    """The held velocity of obstacle (e, j): the velocity held over the coming step and its due time."""
    sp = speed[e, j]
    event = distance <= sp * dt + AT_EVENT  # the event falls in this step: land on it at the end
    pending[e, j] = event
    targets[e, j] = target
    if event:
        vz[e, j] = complex((target.real - p.real) / dt, (target.imag - p.imag) / dt)
        due[e, j] = clock + dt - EVENT_GUARD
    else:
        vz[e, j] = velocity
        due[e, j] = clock + (distance - AT_EVENT) / sp - dt - EVENT_GUARD  # inf where no event ahead


@njit(cache=True, nogil=True, error_model="numpy")
def _path_event(e: int, j: int, kind: int, seg: NDArray[np.intp], sign: NDArray[np.intp],
                n_points: NDArray[np.intp], stopped: NDArray[np.bool_]) -> None:
    """A path obstacle's event: next segment, reverse, or stop."""
    k, sg = seg[e, j], sign[e, j]
    last = k == n_points[e, j] - 2
    if kind == LOOP:
        seg[e, j] = 0 if last else k + 1
    elif kind == STOP:
        if last:
            stopped[e, j] = True
        else:
            seg[e, j] = k - 1 if sg < 0 else k + 1
    elif sg > 0:  # ping-pong forward
        if last:
            sign[e, j] = -1
        else:
            seg[e, j] = k + 1
    elif k == 0:
        sign[e, j] = 1
    else:
        seg[e, j] = k - 1


ADVANCE, PLAN, EVENTS = 0, 1, 2  # what motion_kernel does (one kernel, so a cold cache compiles the rule once)


@njit(cache=True, nogil=True, error_model="numpy")
def motion_kernel(mode: int, z: C128, vz: C128, clock: F64, dt: float, kind: NDArray[np.int8], due: F64,
                  pending: NDArray[np.bool_], target: C128, speed: F64, nominal: C128, box: F64, points: C128,
                  seg_velocity: C128, n_points: NDArray[np.intp], seg: NDArray[np.intp], sign: NDArray[np.intp],
                  stopped: NDArray[np.bool_]) -> float:
    """The sampled-motion rule on the (N, M) arrays of a :class:`~cbf_gym.world.motion_rows.MotionRows`.

    Modes: :data:`ADVANCE` (a step of ``dt``: the clocks, ``z += vz·dt``, then each due obstacle — ``due <= clock``
    — lands on its event point if pending, applies the event and plans its next step);
    :data:`EVENTS` (the same events alone, for positions and clocks already advanced: the single env's step);
    :data:`PLAN` (every event obstacle's coming step of ``dt`` planned from its state now, after a reset or for a
    new ``dt``; passive obstacles — static, constant velocity, padding — are never due, and nothing lands: an event
    point is only ever reached at the end of a step).

    Returns:
        With :data:`PLAN` and :data:`EVENTS`, the earliest due time of any obstacle afterwards [s] (``inf``: none), so
        a caller can skip :data:`EVENTS` until then; ``inf`` with :data:`ADVANCE` (not computed on the hot path).
    """
    n, m = z.shape
    first = math.inf
    land = mode != PLAN
    if mode == ADVANCE:  # the straight lines first, in a call-free loop
        for e in range(n):
            clock[e] += dt
            for j in range(m):
                q, u = z[e, j], vz[e, j]
                z[e, j] = complex(q.real + (u.real * dt - u.imag * 0.0), q.imag + (u.real * 0.0 + u.imag * dt))
    for e in range(n):
        t = clock[e]
        for j in range(m):
            if mode == PLAN and kind[e, j] == PASSIVE:
                due[e, j] = math.inf
                pending[e, j] = False
                continue
            if mode == PLAN or due[e, j] <= t:
                # the rule itself, for obstacle (e, j) at clock t: land on its event point if pending (not when
                # planning), apply the event, plan the next step (a bouncing disc on a wall and moving out of its
                # box reflects that component; a path obstacle standing on its next waypoint takes it, as often as
                # needed; then the held velocity is the nominal one, or shortened to land on the next event)
                kd = kind[e, j]
                p = z[e, j]
                if land and pending[e, j]:
                    p = target[e, j]  # exact, free of the z += vz·dt rounding
                    z[e, j] = p
                    pending[e, j] = False
                    if kd != BOUNCING:
                        _path_event(e, j, kd, seg, sign, n_points, stopped)
                if kd == BOUNCING:
                    x, y = p.real, p.imag
                    vx, vy = nominal[e, j].real, nominal[e, j].imag
                    x_lo, x_hi, y_lo, y_hi = box[e, j, 0], box[e, j, 1], box[e, j, 2], box[e, j, 3]
                    if (vx > 0.0 and x >= x_hi - AT_EVENT) or (vx < 0.0 and x <= x_lo + AT_EVENT):
                        vx = -vx  # on a wall and moving out of the box: the (landed) event, reflect now
                    if (vy > 0.0 and y >= y_hi - AT_EVENT) or (vy < 0.0 and y <= y_lo + AT_EVENT):
                        vy = -vy
                    v = complex(vx, vy)
                    nominal[e, j] = v
                    tc, xt, yt = wall_contact(x, y, vx, vy, x_lo, x_hi, y_lo, y_hi)
                    if tc < math.inf:
                        _hold(e, j, p, t, dt, speed[e, j] * tc, complex(xt, yt), v, vz, due, pending, target, speed)
                    else:
                        _hold(e, j, p, t, dt, math.inf, p, v, vz, due, pending, target, speed)
                else:  # a path: on its next waypoint already (rare), take it and look again, as often as needed
                    forward = sign[e, j] > 0
                    tgt = points[e, j, seg[e, j] + (1 if forward else 0)]
                    distance = math.hypot(tgt.real - p.real, tgt.imag - p.imag)
                    if distance <= AT_EVENT and not stopped[e, j]:
                        for _ in range(points.shape[2]):
                            p = tgt
                            z[e, j] = p
                            _path_event(e, j, kd, seg, sign, n_points, stopped)
                            if stopped[e, j]:
                                break
                            tgt = points[e, j, seg[e, j] + (1 if sign[e, j] > 0 else 0)]
                            distance = math.hypot(tgt.real - p.real, tgt.imag - p.imag)
                            if distance > AT_EVENT:
                                break
                        forward = sign[e, j] > 0
                    if stopped[e, j]:
                        _hold(e, j, p, t, dt, math.inf, p, 0j, vz, due, pending, target, speed)
                    else:
                        sv = seg_velocity[e, j, seg[e, j]]
                        _hold(e, j, p, t, dt, distance, tgt, sv if forward else -sv, vz, due, pending, target, speed)
            if mode != ADVANCE:
                first = min(first, due[e, j])
    return first
