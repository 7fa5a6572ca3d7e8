"""The escape oracle: did *any* collision-free continuation exist, given the obstacles' true future?

The yardstick of a safety filter in traffic. From a robot pose and the obstacles' true centres at the
coming step ends (a copy of the env's own obstacle set, stepped ahead: :func:`obstacle_track`), it searches
input sequences over a horizon T for one that keeps the robot disc clear of every obstacle disc and wall
at every instant: first constant (v, ω) arcs on a grid, then two-segment sequences (a grid input held until
a switch time, then another). Each is checked on the env's geometry with the verifier of the horizon layer
(:func:`cbf_gym.control.plan_geometry.sequence_clearance`, compiled: chords between step ends, less the arc's
deviation — a lower bound that is at most ≈ 4 mm below the true clearance), over plans × steps × obstacles.
"Not found" means none within this search, not a proof that none exists; "found" is a real escape.

:func:`escape_report` answers, for one collision of a stress run, whether an escape existed at the collision
step, at the first infeasible step and 0.5 s / 1 s / 2 s before the collision.

Example:
    >>> import numpy as np
    >>> track = np.full((31, 1), 1.0 + 0j)  # a static obstacle 1 m ahead of the rear axle
    >>> oracle = EscapeOracle(dt=0.1, lookahead=0.15, robot_radius=0.25, v_max=2.0, omega_max=1.5)
    >>> oracle.find(np.zeros(3), track, np.array([0.3]), None).found
    True
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.plan_geometry import body_centres, sequence_clearance
from cbf_gym.core.certificates import Walls

__all__ = ["Escape", "EscapeOracle", "env_obstacle_track", "escape_report", "obstacle_track"]

Complex = NDArray[np.complex128]


def obstacle_track(obstacles: Any, steps: int, dt: float) -> Complex:
    """True obstacle centres at the next ``steps`` step ends, from a deep copy of an obstacle set.

    Args:
        obstacles: An :class:`~cbf_gym.world.obstacles.ObstacleSet` (not modified).
        steps: Number of steps [steps].
        dt: Control period [s].

    Returns:
        Centres, complex (steps + 1, N) [m]; index 0 is now.
    """
    sim = copy.deepcopy(obstacles)
    out = np.empty((steps + 1, len(sim)), dtype=np.complex128)
    out[0] = sim.z
    for k in range(steps):
        sim.step(dt)
        out[k + 1] = sim.z
    return out


def env_obstacle_track(env: Any, steps: int) -> Complex:
    """:func:`obstacle_track` of a cbf_gym env's world (duck-typed: ``env.unwrapped`` holds ``_world``)."""
    world = env.unwrapped._world
    if world is None:
        raise ValueError("reset the env before asking for its obstacle track")
    return obstacle_track(world.obstacles, steps, world.dt)


@dataclass(frozen=True)
class Escape:
    """One oracle answer.

    Attributes:
        found: A collision-free continuation exists (within the search).
        clearance: Its smallest clearance, or the best one tried when none was found [m].
        plan: Its inputs (S, 2) [m/s, rad/s] (the best tried when none was found).
        kind: ``"arc"`` or ``"two-segment"``.
    """

    found: bool
    clearance: float
    plan: NDArray[np.float64]
    kind: str


class EscapeOracle:
    """Search collision-free continuations on a grid of arcs, then of two-segment sequences.

    Args:
        dt: Control period [s].
        lookahead: l [m].
        robot_radius: [m].
        v_max: [m/s].
        omega_max: [rad/s].
        horizon: T [s].
        arc_grid: (speeds, turn rates) of the constant-arc grid.
        segment_grid: (speeds, turn rates) of each segment of the two-segment sequences.
        switch_times: When the second segment starts [s].
        chunk: Plans per vectorised pass.
    """

    def __init__(self, dt: float, lookahead: float, robot_radius: float, v_max: float, omega_max: float,
                 horizon: float = 3.0, arc_grid: tuple[int, int] = (21, 15), segment_grid: tuple[int, int] = (9, 7),
                 switch_times: tuple[float, ...] = (0.3, 0.6, 1.0, 1.5), chunk: int = 1024) -> None:
        if not (math.isfinite(horizon) and horizon >= 2 * dt):
            raise ValueError(f"horizon must be at least two steps, got {horizon!r}")
        self.dt, self.lookahead, self.radius = float(dt), float(lookahead), float(robot_radius)
        self.steps = round(horizon / dt)
        self.chunk = int(chunk)
        s = self.steps

        def grid(n: tuple[int, int]) -> NDArray[np.float64]:
            v, w = np.meshgrid(np.linspace(-v_max, v_max, n[0]), np.linspace(-omega_max, omega_max, n[1]),
                               indexing="ij")
            return np.stack((v.ravel(), w.ravel()), axis=-1)

        arcs = np.repeat(grid(arc_grid)[:, None, :], s, axis=1)
        g = grid(segment_grid)
        two = []
        for t in switch_times:
            n1 = min(s - 1, max(1, round(t / dt)))
            first = np.broadcast_to(g[:, None, None, :], (len(g), len(g), n1, 2))
            second = np.broadcast_to(g[None, :, None, :], (len(g), len(g), s - n1, 2))
            seq = np.concatenate((first, second), axis=2)
            two.append(seq.reshape(-1, s, 2))
        self.sets = [("arc", arcs), ("two-segment", np.concatenate(two))]
        self._body = [(name, seqs, *body_centres(seqs, self.dt, self.lookahead)) for name, seqs in self.sets]

    @classmethod
    def for_env(cls, env: Any, horizon: float = 3.0, **kwargs: Any) -> EscapeOracle:
        """An oracle with a cbf_gym env's robot geometry, bounds and dt."""
        p = env.unwrapped.params
        return cls(p.sim.dt, p.robot.lookahead, p.robot.radius, p.robot.v_max, p.robot.omega_max, horizon,
                   **kwargs)

    def find(self, pose: NDArray[np.float64], track: Complex, radii: NDArray[np.float64],
             walls: Walls | None) -> Escape:
        """Search an escape from ``pose`` against the obstacle ``track``.

        Args:
            pose: Rear-axle pose (x [m], y [m], θ [rad]).
            track: True obstacle centres at the next step ends, complex (≥ S + 1, M) [m].
            radii: Obstacle radii (M,) [m].
            walls: Arena walls, or ``None``.

        Returns:
            The first escape found (arcs first), or the best plan tried.
        """
        s = self.steps
        if track.shape[0] < s + 1:
            raise ValueError(f"track must cover {s + 1} step ends, got {track.shape[0]}")
        tr = np.ascontiguousarray(track[: s + 1], dtype=np.complex128)
        m = track.shape[1]
        reach = np.asarray(radii, dtype=np.float64).reshape(m) + self.radius
        mask = np.ones(m, dtype=np.bool_)
        if walls is None or not len(walls):
            normals, offsets = np.zeros((0, 2)), np.zeros(0)
        else:
            normals, offsets = np.ascontiguousarray(walls.normals), np.ascontiguousarray(walls.offsets)
        wmask = np.ones(offsets.shape[0], dtype=np.bool_)
        p = np.ascontiguousarray(pose, dtype=np.float64)
        best: tuple[float, NDArray[np.float64], str] = (-math.inf, np.zeros((s, 2)), "arc")
        for name, seqs, q, dev in self._body:
            for start in range(0, seqs.shape[0], self.chunk):
                sl = slice(start, start + self.chunk)
                c = np.empty(q[sl].shape[0])
                sequence_clearance(p, q[sl], dev[sl], tr, reach, mask, normals, offsets, wmask, self.radius, c)
                i = int(c.argmax())
                if c[i] > best[0]:
                    best = (float(c[i]), seqs[sl][i], name)
                if c[i] >= 0.0:
                    return Escape(True, float(c[i]), seqs[sl][i].copy(), name)
        return Escape(False, best[0], best[1].copy(), best[2])


def escape_report(oracle: EscapeOracle, poses: NDArray[np.float64], track: Complex, radii: NDArray[np.float64],
                  walls: Walls | None, collision_step: int, first_infeasible_step: int | None) -> dict[str, Any]:
    """Whether an escape existed at the moments that explain one collision.

    Args:
        oracle: The oracle.
        poses: Rear-axle pose at the start of every step of the episode (≥ collision_step + 1, 3).
        track: True obstacle centres at every step end from the episode's start, complex
            (≥ collision_step + S + 1, M) [m].
        radii: Obstacle radii (M,) [m].
        walls: Arena walls, or ``None``.
        collision_step: Index of the step during which the collision happened.
        first_infeasible_step: Index of the first step of the last run of infeasible QPs before it, if any.

    Returns:
        ``{"collision": bool, "first_infeasible": bool | None, "0.5s": ..., "1s": ..., "2s": ...}`` (``None``
        where that moment falls before the episode's start or there was no infeasible step).
    """
    moments: dict[str, int | None] = {"collision": collision_step, "first_infeasible": first_infeasible_step}
    for label, seconds in (("0.5s", 0.5), ("1s", 1.0), ("2s", 2.0)):
        k = collision_step - round(seconds / oracle.dt)
        moments[label] = k if k >= 0 else None
    out: dict[str, Any] = {}
    for label, k in moments.items():
        out[label] = None if k is None else oracle.find(poses[k], track[k:], radii, walls).found
    return out
