"""Plan geometry of the horizon layer, compiled (numba): robot plans against obstacle tracks.

A *plan* is a sequence of inputs (v [m/s], ω [rad/s]), each held over one control step of dt. Its robot centre
moves on a circular arc in each step; every obstacle moves on the straight chord between its centres at
consecutive step ends (the env's sampled motion). The verifier bounds the plan's clearance from below, exactly and
cheaply: per step, the closest approach of the chord between the relative positions at the step's ends (exact for a
straight-driving robot), less the arc's largest deviation from its chord, L·|ω·dt|/8 (L the centre's path length in
the step, at most ≈ 3.8 mm with the paper's bounds). Walls ``n·c ≤ d`` are linear in the centre: their minimum over
a chord is at an end. The result is never above the true smallest clearance over the plan.

The body-frame trick: the unicycle is SE(2)-equivariant, so the centres of a fixed input sequence from pose
(p, θ) are ``p + e^{iθ}·q`` with ``q`` the centres from the origin, computed once (:func:`body_centres`).
The numpy formulas these kernels implement are the tests' oracle (``tests/oracles/horizon.py``).

Example:
    >>> import numpy as np
    >>> q, dev = body_centres(np.array([[[1.0, 0.0]] * 10]), dt=0.1, lookahead=0.15)
    >>> np.round(q[0, [0, -1]].real, 3).tolist()  # 1 m/s straight for 1 s: the centre moves 1 m
    [0.15, 1.15]
"""

from __future__ import annotations

import cmath
import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cbf_gym.params import HorizonParams

__all__ = [
    "SMALL_TURN",
    "arc",
    "backup_library",
    "body_centres",
    "candidate_grid",
    "held_prefix_clearance",
    "hold_clearance",
    "plan_clearance",
    "remaining_clearance",
    "sequence_clearance",
]

SMALL_TURN = 1e-9  # [rad] below this |ω·dt| a step uses the straight-line limit of the arc

F64 = NDArray[np.float64]
C128 = NDArray[np.complex128]
B = NDArray[np.bool_]


@njit(cache=True, nogil=True, error_model="numpy")
def arc(x: float, y: float, th: float, v: float, w: float, dt: float) -> tuple[float, float, float]:
    """The exact zero-order-hold arc of (v, ω) over ``dt`` from the rear axle (x, y, θ); θ not wrapped.

    The one implementation of the unicycle's step: the env's (:func:`cbf_gym.envs.step_kernels.arc_kernel`) and every
    plan's here. The rear axle follows a circle of radius v/ω, a straight chord along the mean heading when
    |ω·dt| ≤ :data:`SMALL_TURN` (the arc's second-order limit).
    """
    dth = w * dt
    th1 = th + dth
    if abs(dth) > SMALL_TURN:
        ratio = v / w
        return x + ratio * (math.sin(th1) - math.sin(th)), y - ratio * (math.cos(th1) - math.cos(th)), th1
    mid = th + 0.5 * dth
    vdt = v * dt
    return x + vdt * math.cos(mid), y + vdt * math.sin(mid), th1


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _arc(v: float, w: float, th: float, dt: float) -> complex:
    """Rear-axle displacement of one held-input step from heading ``th``, complex [m] (:func:`arc` from the origin)."""
    x1, y1, _ = arc(0.0, 0.0, th, v, w, dt)
    return complex(x1, y1)


@njit(cache=True, nogil=True, error_model="numpy")
def body_centres(inputs: F64, dt: float, lookahead: float) -> tuple[C128, F64]:
    """Robot centres of input sequences driven from the origin, and each step's arc deviation.

    Args:
        inputs: Sequences (P, S, 2) (v [m/s], ω [rad/s]).
        dt: Step [s].
        lookahead: l [m].

    Returns:
        ``(q, dev)``: centres at the S + 1 step ends from pose (0, 0, 0), complex (P, S + 1) [m], and the
        arc-to-chord deviation bound of each step (P, S) [m].
    """
    n, s = inputs.shape[0], inputs.shape[1]
    q = np.empty((n, s + 1), dtype=np.complex128)
    dev = np.empty((n, s))
    for i in range(n):
        th = 0.0
        p = 0j
        q[i, 0] = lookahead
        for k in range(s):
            v, w = inputs[i, k, 0], inputs[i, k, 1]
            p += _arc(v, w, th, dt)
            th += w * dt
            q[i, k + 1] = p + lookahead * cmath.exp(1j * th)
            dev[i, k] = math.hypot(v, lookahead * w) * dt * abs(w * dt) / 8.0
    return q, dev


@njit(cache=True, nogil=True, error_model="numpy")
def _wall_min(c: complex, normals: F64, offsets: F64, wmask: B, radius: float) -> float:
    """Smallest wall clearance of the robot disc centred at ``c`` [m] (+inf without walls)."""
    best = math.inf
    for j in range(offsets.shape[0]):
        if wmask[j]:
            best = min(best, offsets[j] - normals[j, 0] * c.real - normals[j, 1] * c.imag)
    return best - radius


@njit(cache=True, nogil=True, error_model="numpy")
def _step_clearance(c0: complex, c1: complex, t0: NDArray[np.complex128], t1: NDArray[np.complex128], reach: F64,
                    omask: B, bound: float) -> float:
    """Smallest obstacle clearance over one step: the centre chord c0→c1 against the obstacle chords t0→t1 [m].

    Values at or above ``bound`` do not matter to the caller: an obstacle whose squared closest approach shows it
    cannot come below ``bound`` is skipped without its square root (the result is then ``min(true, ≥ bound)``).
    """
    best = math.inf
    for j in range(reach.shape[0]):
        if not omask[j]:
            continue
        ax, ay = t0[j].real - c0.real, t0[j].imag - c0.imag
        e = t1[j] - c1
        dx, dy = e.real - ax, e.imag - ay
        dd = dx * dx + dy * dy
        lim = min(best, bound) + reach[j]
        aa = ax * ax + ay * ay
        if lim > 0.0 and aa >= lim * lim and aa >= (lim + math.sqrt(dd)) ** 2:
            continue  # |a + τd| ≥ |a| − |d| ≥ lim: this obstacle cannot matter in this step (no division)
        tau = -(ax * dx + ay * dy) / (dd + 1e-300)
        tau = min(max(tau, 0.0), 1.0)
        px, py = ax + tau * dx, ay + tau * dy
        q = px * px + py * py
        if lim > 0.0 and q >= lim * lim:
            continue
        best = min(best, math.sqrt(q) - reach[j])
    return best


@njit(cache=True, nogil=True, error_model="numpy")
def plan_clearance(x: float, y: float, th: float, v: float, w: float, q: C128, dev: F64, track: C128, reach: F64,
                   omask: B, normals: F64, offsets: F64, wmask: B, dt: float,
                   lookahead: float, radius: float, cutoff: float) -> float:
    """Clearance of one plan: ``(v, ω)`` held one step from pose (x, y, θ), then a backup [m] (:func:`hold_clearance`).

    Args:
        x: Rear axle x [m].
        y: Rear axle y [m].
        th: Heading [rad].
        v: First input's speed [m/s].
        w: First input's turn rate [rad/s].
        q: The backup's body-frame centres, complex (S,) [m] (:func:`body_centres` of S − 1 inputs).
        dev: Its deviations (S − 1,) [m].
        track: Obstacle centres at the S + 1 step ends, complex (S + 1, M) [m].
        reach: Obstacle radius + robot radius (M,) [m].
        omask: Real obstacle columns (M,).
        normals: Wall normals (W, 2) of ``n·c ≤ d`` on the robot centre.
        offsets: d (W,) [m].
        wmask: Real wall rows (W,).
        dt: Step [s].
        lookahead: l [m].
        radius: Robot radius [m].
        cutoff: Stop as soon as the running minimum is below this [m] (``-inf``: the exact bound).

    Returns:
        The lower bound on the plan's smallest clearance [m] (+inf with nothing to hit).
    """
    # np.int64(1), not the literal 1: one compiled hold_clearance for both callers, not two
    return hold_clearance(x, y, th, v, w, np.int64(1), q, dev, track, reach, omask, normals, offsets, wmask, dt,
                          lookahead, radius, cutoff)


@njit(cache=True, nogil=True, error_model="numpy")
def hold_clearance(x: float, y: float, th: float, v: float, w: float, hold: int, q: C128, dev: F64, track: C128,
                   reach: F64, omask: B, normals: F64, offsets: F64, wmask: B, dt: float, lookahead: float,
                   radius: float, cutoff: float) -> float:
    """Clearance of a held plan: ``(v, ω)`` held ``hold`` steps, then a backup's first S − ``hold`` steps [m].

    The same bound as :func:`plan_clearance` (which is ``hold`` = 1); S is the number of steps of ``track``.

    Args:
        x: Rear axle x [m].
        y: Rear axle y [m].
        th: Heading [rad].
        v: The held input's speed [m/s].
        w: The held input's turn rate [rad/s].
        hold: Steps the first input is held, 1 ≤ hold ≤ S − 1.
        q: The backup's body-frame centres, complex (S,) [m] (:func:`body_centres` of S − 1 inputs).
        dev: Its deviations (S − 1,) [m].
        track: Obstacle centres at the S + 1 step ends, complex (S + 1, M) [m].
        reach: Obstacle radius + robot radius (M,) [m].
        omask: Real obstacle columns (M,).
        normals: Wall normals (W, 2) of ``n·c ≤ d`` on the robot centre.
        offsets: d (W,) [m].
        wmask: Real wall rows (W,).
        dt: Step [s].
        lookahead: l [m].
        radius: Robot radius [m].
        cutoff: Stop as soon as the running minimum is below this [m] (``-inf``: the exact bound).

    Returns:
        The lower bound on the plan's smallest clearance [m] (below ``cutoff`` as soon as one step is).
    """
    return held_prefix_clearance(x, y, th, v, w, hold, q, dev, track, reach, omask, normals, offsets, wmask, dt,
                                 lookahead, radius, cutoff, track.shape[0] - 1)


@njit(cache=True, nogil=True, error_model="numpy")
def held_prefix_clearance(x: float, y: float, th: float, v: float, w: float, hold: int, q: C128, dev: F64,
                          track: C128, reach: F64, omask: B, normals: F64, offsets: F64, wmask: B, dt: float,
                          lookahead: float, radius: float, cutoff: float, s: int) -> float:
    """:func:`hold_clearance` over the plan's first ``s`` steps only (``s`` ≤ S) [m].

    The same arithmetic step by step, so with ``s`` = ``hold`` it is the bound of the held input alone, a value the
    whole plan's bound can never exceed — nor that of the same input held longer.
    """
    base = complex(x, y)
    ph = th
    prev = base + lookahead * cmath.exp(1j * th)
    wall_prev = _wall_min(prev, normals, offsets, wmask, radius)
    d_hold = math.hypot(v, lookahead * w) * dt * abs(w * dt) / 8.0
    best = math.inf
    rot, origin = 1.0 + 0j, base  # the pose where the backup starts (set at the last held step)
    for k in range(s):
        if k < hold:
            base += _arc(v, w, ph, dt)
            ph += w * dt
            cur = base + lookahead * cmath.exp(1j * ph)
            dk = d_hold
            if k == hold - 1:
                rot = cmath.exp(1j * ph)
                origin = base
        else:
            cur = origin + rot * q[k - hold + 1]
            dk = dev[k - hold]
        wall_cur = _wall_min(cur, normals, offsets, wmask, radius)
        c = min(_step_clearance(prev, cur, track[k], track[k + 1], reach, omask, best + dk), wall_prev, wall_cur)
        best = min(best, c - dk)
        if best < cutoff:
            return best
        prev, wall_prev = cur, wall_cur
    return best


@njit(cache=True, nogil=True, error_model="numpy")
def remaining_clearance(x: float, y: float, th: float, plan: F64, start: int, track: C128, reach: F64,
                        omask: B, normals: F64, offsets: F64, wmask: B, dt: float,
                        lookahead: float, radius: float, stop_to_end: bool) -> tuple[float, float]:
    """Clearance of the rest of a plan, ``plan[start:]``, from pose (x, y, θ), and of that rest then standing still [m].

    Returns:
        ``(rest, stopped)``: the rest's bound, and, with ``stop_to_end``, the bound of the rest followed by the robot
        staying where the plan ends until the track's last step (the rest checked over the whole horizon, not only
        over what is left of it; one scan gives both). Without it ``stopped`` is ``rest``.
    """
    base = complex(x, y)
    rot = cmath.exp(1j * th)
    p = 0j
    ph = 0.0
    prev = base + rot * lookahead
    wall_prev = _wall_min(prev, normals, offsets, wmask, radius)
    best = math.inf
    for k in range(start, plan.shape[0]):
        v, w = plan[k, 0], plan[k, 1]
        p += _arc(v, w, ph, dt)
        ph += w * dt
        cur = base + rot * (p + lookahead * cmath.exp(1j * ph))
        i = k - start
        dk = math.hypot(v, lookahead * w) * dt * abs(w * dt) / 8.0
        wall_cur = _wall_min(cur, normals, offsets, wmask, radius)
        c = min(_step_clearance(prev, cur, track[i], track[i + 1], reach, omask, best + dk), wall_prev, wall_cur)
        best = min(best, c - dk)
        prev, wall_prev = cur, wall_cur
    rest = best
    if stop_to_end:
        for i in range(plan.shape[0] - start, track.shape[0] - 1):  # stopped where the plan ends, to the track's end
            c = min(_step_clearance(prev, prev, track[i], track[i + 1], reach, omask, best), wall_prev)
            best = min(best, c)
    return rest, best


@njit(cache=True, nogil=True, error_model="numpy")
def sequence_clearance(pose: F64, q: C128, dev: F64, track: C128, reach: F64, omask: B, normals: F64, offsets: F64,
                       wmask: B, radius: float, out: F64) -> None:
    """Clearances of P body-frame sequences driven from one pose, written into ``out`` (P,) [m].

    Args:
        pose: Rear-axle pose (3,) [m, m, rad].
        q: Body-frame centres of the sequences, complex (P, S + 1) [m] (:func:`body_centres`).
        dev: Their deviations (P, S) [m].
        track: Obstacle centres at the S + 1 step ends, complex (S + 1, M) [m].
        reach: Obstacle radius + robot radius (M,) [m].
        omask: Real obstacle columns (M,).
        normals: Wall normals (W, 2).
        offsets: Wall offsets (W,) [m].
        wmask: Real wall rows (W,).
        radius: Robot radius [m].
        out: Output (P,) [m].
    """
    base = complex(pose[0], pose[1])
    rot = cmath.exp(1j * pose[2])
    for i in range(q.shape[0]):
        prev = base + rot * q[i, 0]
        wall_prev = _wall_min(prev, normals, offsets, wmask, radius)
        best = math.inf
        for k in range(dev.shape[1]):
            cur = base + rot * q[i, k + 1]
            dk = dev[i, k]
            wall_cur = _wall_min(cur, normals, offsets, wmask, radius)
            c = min(_step_clearance(prev, cur, track[k], track[k + 1], reach, omask, best + dk), wall_prev, wall_cur)
            best = min(best, c - dk)
            prev, wall_prev = cur, wall_cur
        out[i] = best


def backup_library(params: HorizonParams, v_max: float, omega_max: float, dt: float,
                   steps: int) -> tuple[NDArray[np.float64], list[str]]:
    """The backup manoeuvres, as input sequences of ``steps`` steps, with a name each.

    Brake; each speed of ``params.backup_speeds`` ahead and astern, straight and at ±ω_max; spin in place
    at ±ω_max; and two-segment manoeuvres for each of ``params.switch_times``: spin in place, or turn at full
    speed, then drive straight at full speed (ahead and astern).

    Args:
        params: Horizon parameters.
        v_max: [m/s].
        omega_max: [rad/s].
        dt: Step [s].
        steps: Length of each sequence [steps].

    Returns:
        ``(inputs (K, steps, 2), names)``.
    """
    seqs: list[NDArray[np.float64]] = []
    names: list[str] = []

    def add(name: str, u1: tuple[float, float], n1: int = 0, u0: tuple[float, float] = (0.0, 0.0)) -> None:
        seq = np.empty((steps, 2))
        seq[:n1] = u0
        seq[n1:] = u1
        seqs.append(seq)
        names.append(name)

    add("brake", (0.0, 0.0))
    for f in params.backup_speeds:
        for sv in (1.0, -1.0):
            for sw in (0.0, 1.0, -1.0):
                add(f"arc({sv * f:+g}v, {sw:+g}w)", (sv * f * v_max, sw * omega_max))
    for sw in (1.0, -1.0):
        add(f"spin({sw:+g}w)", (0.0, sw * omega_max))
    for t in params.switch_times:
        n1 = min(steps, max(1, round(t / dt)))
        for sw in (1.0, -1.0):
            for sv in (1.0, -1.0):
                add(f"spin({sw:+g}w,{t:g}s)+line({sv:+g}v)", (sv * v_max, 0.0), n1, (0.0, sw * omega_max))
                add(f"arc({sv:+g}v,{sw:+g}w,{t:g}s)+line({sv:+g}v)", (sv * v_max, 0.0), n1,
                    (sv * v_max, sw * omega_max))
    return np.stack(seqs), names


def candidate_grid(params: HorizonParams, v_max: float, omega_max: float,
                   shape: tuple[int, int] | None = None) -> NDArray[np.float64]:
    """The search's candidate first inputs: a (search_speeds × search_turns) grid over the input box (C, 2).

    With ``shape`` = (speeds, turn rates), that grid instead (one point: the box's centre).
    """
    ns, nt = (params.search_speeds, params.search_turns) if shape is None else shape
    v = np.linspace(-v_max, v_max, ns) if ns > 1 else np.zeros(1)
    w = np.linspace(-omega_max, omega_max, nt) if nt > 1 else np.zeros(1)
    vv, ww = np.meshgrid(v, w, indexing="ij")
    return np.stack((vv.ravel(), ww.ravel()), axis=-1)
