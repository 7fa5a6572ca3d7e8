"""Plan verification kernels of the horizon layer: robot plans against obstacle tracks, batched (pure numpy).

A *plan* is a sequence of S inputs (v [m/s], ω [rad/s]), each held over one control step of dt. Its robot
centre moves on a circular arc in each step; every obstacle moves on the straight chord between its
centres at consecutive step ends (the env's sampled motion). The verifier bounds the plan's clearance from
below, exactly and cheaply: per step, the closest approach of the chord between the relative positions at
the step's ends (:func:`cbf_gym.envs.sweep.closest_approach`, exact for a straight-driving robot), less the
arc's largest deviation from its chord, L·|ω·dt|/8 (L the centre's path length in the step, at most
≈ 3.8 mm with the paper's bounds). Walls ``n·c ≤ d`` are linear in the centre: their minimum over a chord
is at an end. The result is never above the true smallest clearance over the plan.

Everything has a leading batch axis B (worlds), so a batched filter can verify N envs in one pass; padded
obstacle and wall rows are masked out. The body-frame trick: the unicycle is SE(2)-equivariant, so the
centres of a fixed input sequence from pose (p, θ) are ``p + e^{iθ}·q`` with ``q`` the centres from the
origin, computed once (:func:`body_centres`).

Example:
    >>> import numpy as np
    >>> q, dev = body_centres(np.array([[[1.0, 0.0]] * 10]), dt=0.1, lookahead=0.15)
    >>> np.round(q[0, [0, -1]].real, 3).tolist()  # 1 m/s straight for 1 s: the centre moves 1 m
    [0.15, 1.15]
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.plan_geometry import backup_library, candidate_grid  # construction, not a formula to check

__all__ = [
    "backup_library",
    "body_centres",
    "candidate_grid",
    "plan_clearance",
    "single_plan_clearance",
    "step_poses",
    "track_clearance",
]

Complex = NDArray[np.complex128]
_SMALL_TURN = 1e-9  # [rad] below this |ω·dt| a step uses the straight-line limit (as core.dynamics.step_exact)


def _arc_displacement(v: NDArray[np.float64], w: NDArray[np.float64], th: NDArray[np.float64],
                      dt: float) -> Complex:
    """Rear-axle displacement of one held-input step from heading ``th``, complex [m] (element-wise)."""
    dth = w * dt
    turning = np.abs(dth) > _SMALL_TURN
    safe_w = np.where(turning, w, 1.0)
    arc = v / safe_w * (np.exp(1j * (th + dth)) - np.exp(1j * th)) * -1j
    straight = v * dt * np.exp(1j * (th + 0.5 * dth))
    return np.where(turning, arc, straight)


def step_poses(pose: NDArray[np.float64], u: NDArray[np.float64], dt: float) -> tuple[Complex, NDArray[np.float64]]:
    """Rear axle (complex [m]) and heading [rad] after one held step, element-wise.

    Args:
        pose: Rear-axle poses (..., 3) (x [m], y [m], θ [rad]).
        u: Inputs (..., 2) (v [m/s], ω [rad/s]), broadcast against ``pose``'s leading shape.
        dt: Step [s].
    """
    th = pose[..., 2]
    p = pose[..., 0] + 1j * pose[..., 1] + _arc_displacement(u[..., 0], u[..., 1], th, dt)
    return p, th + u[..., 1] * dt


def body_centres(inputs: NDArray[np.float64], dt: float, lookahead: float) -> tuple[Complex, NDArray[np.float64]]:
    """Robot centres of input sequences driven from the origin, and each step's arc deviation.

    Args:
        inputs: Sequences (P, S, 2) (v [m/s], ω [rad/s]).
        dt: Step [s].
        lookahead: l [m].

    Returns:
        ``(q, dev)``: centres at the S + 1 step ends from pose (0, 0, 0), complex (P, S + 1) [m], and the
        arc-to-chord deviation bound of each step (P, S) [m].
    """
    v, w = inputs[..., 0], inputs[..., 1]
    th = np.concatenate((np.zeros((*v.shape[:-1], 1)), np.cumsum(w * dt, axis=-1)), axis=-1)
    disp = _arc_displacement(v, w, th[..., :-1], dt)
    p = np.concatenate((np.zeros((*v.shape[:-1], 1), dtype=np.complex128), np.cumsum(disp, axis=-1)), axis=-1)
    q = p + lookahead * np.exp(1j * th)
    dev = np.hypot(v, lookahead * w) * dt * np.abs(w * dt) / 8.0
    return q, dev


def track_clearance(centres: Complex, dev: NDArray[np.float64], track: Complex, radii: NDArray[np.float64],
                    obstacle_mask: NDArray[np.bool_], wall_normals: NDArray[np.float64],
                    wall_offsets: NDArray[np.float64], wall_mask: NDArray[np.bool_],
                    robot_radius: float) -> NDArray[np.float64]:
    """Lower bound on each plan's smallest clearance to every obstacle and wall [m].

    Args:
        centres: Robot centres at the step ends, complex (B, X, S + 1) [m] (X plans per world).
        dev: Arc-to-chord deviation of each step (B, X, S) [m].
        track: Obstacle centres at the same step ends, complex (B, S + 1, M) [m].
        radii: Obstacle radii (B, M) [m].
        obstacle_mask: Real obstacle rows (B, M).
        wall_normals: (B, W, 2) outward normals of ``n·c ≤ d`` on the robot centre.
        wall_offsets: d (B, W) [m].
        wall_mask: Real wall rows (B, W).
        robot_radius: [m].

    Returns:
        Clearances (B, X) [m] (+inf with nothing to hit).
    """
    b, x, s1 = centres.shape
    if track.shape[-1]:
        rel = track[:, None, :, :] - centres[..., None]  # (B, X, S + 1, M)
        a = rel[:, :, :-1]
        d = rel[:, :, 1:] - a
        tau = (a * d.conjugate()).real
        tau /= -((d * d.conjugate()).real + 1e-300)
        np.clip(tau, 0.0, 1.0, out=tau)
        dist = np.abs(a + tau * d)
        dist -= np.where(obstacle_mask, radii + robot_radius, -np.inf)[:, None, None, :]
        best = dist.min(axis=-1)
    else:
        best = np.full((b, x, s1 - 1), np.inf)
    if wall_offsets.shape[-1]:
        off = np.where(wall_mask, wall_offsets, np.inf)[:, None, None, :]
        wall = (off - wall_normals[:, None, None, :, 0] * centres.real[..., None]
                - wall_normals[:, None, None, :, 1] * centres.imag[..., None]).min(axis=-1)
        np.minimum(best, wall[..., :-1] - robot_radius, out=best)
        np.minimum(best, wall[..., 1:] - robot_radius, out=best)
    best -= dev
    return best.min(axis=-1)


def plan_clearance(pose: NDArray[np.float64], first: NDArray[np.float64], backup_q: Complex,
                   backup_dev: NDArray[np.float64], track: Complex, radii: NDArray[np.float64],
                   obstacle_mask: NDArray[np.bool_], wall_normals: NDArray[np.float64],
                   wall_offsets: NDArray[np.float64], wall_mask: NDArray[np.bool_], dt: float, lookahead: float,
                   robot_radius: float) -> NDArray[np.float64]:
    """Clearance of every (first step, backup) plan: a first input held one step, then a backup manoeuvre.

    Args:
        pose: Rear-axle poses now (B, 3) [m, m, rad].
        first: First inputs (B, C, 2) [m/s, rad/s].
        backup_q: Body-frame centres of the K backups, complex (K, S) [m] (from :func:`body_centres` of
            sequences of S − 1 inputs).
        backup_dev: Their deviations (K, S − 1) [m].
        track: Obstacle centres at the S + 1 step ends, complex (B, S + 1, M) [m].
        radii: Obstacle radii (B, M) [m].
        obstacle_mask: Real obstacle rows (B, M).
        wall_normals: (B, W, 2), as :func:`track_clearance`.
        wall_offsets: (B, W) [m].
        wall_mask: Real wall rows (B, W).
        dt: Step [s].
        lookahead: l [m].
        robot_radius: [m].

    Returns:
        Clearances (B, C, K) [m].
    """
    b, c = first.shape[:2]
    k, s = backup_q.shape
    th0 = pose[:, 2]
    p1, th1 = step_poses(pose[:, None, :], first, dt)  # (B, C)
    centres = np.empty((b, c, k, s + 1), dtype=np.complex128)
    centres[..., 0] = (pose[:, 0] + 1j * pose[:, 1] + lookahead * np.exp(1j * th0))[:, None, None]
    np.multiply(np.exp(1j * th1)[..., None, None], backup_q, out=centres[..., 1:])
    centres[..., 1:] += p1[..., None, None]
    dev = np.empty((b, c, k, s))
    v, w = first[..., 0], first[..., 1]
    dev[..., 0] = (np.hypot(v, lookahead * w) * (dt * dt / 8.0) * np.abs(w))[..., None]
    dev[..., 1:] = backup_dev
    out = track_clearance(centres.reshape(b, c * k, s + 1), dev.reshape(b, c * k, s), track, radii,
                          obstacle_mask, wall_normals, wall_offsets, wall_mask, robot_radius)
    return out.reshape(b, c, k)


def single_plan_clearance(pose: NDArray[np.float64], u: NDArray[np.float64], q: Complex, dev: NDArray[np.float64],
                          track: Complex, reach: NDArray[np.float64], wall_normals: NDArray[np.float64],
                          wall_offsets: NDArray[np.float64], dt: float, lookahead: float,
                          robot_radius: float) -> float:
    """:func:`plan_clearance` of one (first step, backup) plan in one world: the single filter's hot path.

    Args:
        pose: Rear-axle pose (3,) [m, m, rad].
        u: First input (2,) [m/s, rad/s].
        q: The backup's body-frame centres, complex (S,) [m].
        dev: Its deviations (S − 1,) [m].
        track: Obstacle centres, complex (S + 1, M) [m].
        reach: Obstacle radius + robot radius (M,) [m].
        wall_normals: (W, 2).
        wall_offsets: (W,) [m].
        dt: Step [s].
        lookahead: l [m].
        robot_radius: [m].

    Returns:
        The plan's clearance [m] (equal to :func:`plan_clearance` up to rounding).
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    v, w = float(u[0]), float(u[1])
    dth = w * dt
    if abs(dth) > _SMALL_TURN:
        p1 = complex(x, y) - 1j * v / w * (complex(math.cos(th + dth), math.sin(th + dth))
                                           - complex(math.cos(th), math.sin(th)))
    else:
        p1 = complex(x, y) + v * dt * complex(math.cos(th + 0.5 * dth), math.sin(th + 0.5 * dth))
    c = np.empty(q.shape[0] + 1, dtype=np.complex128)
    c[0] = complex(x + lookahead * math.cos(th), y + lookahead * math.sin(th))
    np.multiply(q, complex(math.cos(th + dth), math.sin(th + dth)), out=c[1:])
    c[1:] += p1
    if track.shape[1]:
        rel = track - c[:, None]
        a = rel[:-1]
        d = rel[1:] - a
        t = (a * d.conjugate()).real
        t /= -((d * d.conjugate()).real + 1e-300)
        np.clip(t, 0.0, 1.0, out=t)
        dist = np.abs(a + t * d)
        dist -= reach
        best = dist.min(axis=1)
    else:
        best = np.full(q.shape[0], np.inf)
    if wall_offsets.shape[0]:
        wall = (wall_offsets[None, :] - np.outer(c.real, wall_normals[:, 0])
                - np.outer(c.imag, wall_normals[:, 1])).min(axis=1) - robot_radius
        np.minimum(best, wall[:-1], out=best)
        np.minimum(best, wall[1:], out=best)
    best[0] -= math.hypot(v, lookahead * w) * dt * abs(dth) / 8.0
    best[1:] -= dev
    return float(best.min())
