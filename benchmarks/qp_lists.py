"""The QP lists the solver benchmark replays: the paper's scenarios step by step, and random scaling scenes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.controllers import CLFCBFQP
from cbf_gym.core.qp import QPProblem
from cbf_gym.envs.simulation import simulate
from cbf_gym.params import Params
from cbf_gym.world.obstacles import ObstacleSet
from cbf_gym.world.scenarios import Scenario

__all__ = ["LAYOUTS", "Step", "build_problems", "replay_steps", "scaling_steps"]

LAYOUTS = ("far", "crowded")


@dataclass
class Step:
    """The controller inputs of one QP (kept to time the assembly)."""

    state: NDArray[np.float64]
    goal: NDArray[np.float64]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]
    radii: NDArray[np.float64]
    u_ref: NDArray[np.float64]


def replay_steps(scenario: Scenario, params: Params) -> tuple[list[Step], NDArray[np.float64]]:
    """Simulate ``scenario`` once and return every step's controller inputs and the logged controls.

    Obstacle velocities come from re-running the scenario's obstacle set; its positions are checked
    against the logged ones.
    """
    traj = simulate(scenario, params=params)
    obstacles = ObstacleSet(scenario.obstacles, dt=params.sim.dt)
    steps: list[Step] = []
    for k in range(traj.u.shape[0]):
        if not np.allclose(obstacles.positions, traj.obstacle_positions[k], atol=1e-12):
            raise RuntimeError(f"obstacle replay diverged from the log at step {k}")
        u_ref = traj.u[k - 1] if k else np.zeros(2)
        steps.append(Step(traj.states[k].copy(), traj.goal.copy(), obstacles.positions.copy(),
                          obstacles.velocities.copy(), obstacles.radii.copy(), u_ref.copy()))
        obstacles.step(params.sim.dt)
    return steps, traj.u


def build_problems(ctrl: CLFCBFQP, steps: Sequence[Step]) -> list[QPProblem]:
    """The QP of every step, as assembled by ``ctrl`` (copied)."""
    out = []
    for s in steps:
        ctrl.solve(s.state, s.goal, s.positions, s.velocities, s.radii, s.u_ref)
        assert ctrl.last_problem is not None
        out.append(ctrl.last_problem.copy())
    return out


def scaling_steps(layout: str, n: int, k: int, rng: np.random.Generator, params: Params) -> list[Step]:
    """``k`` random QP inputs with ``n`` obstacles in the ``"far"`` or ``"crowded"`` layout.

    The robot's rear axle is at the origin with a random heading, the goal 2–6 m away in a random
    direction, u_ref uniform in the box. "far": obstacles of radius 0.2–0.6 m whose centres are 2–50 m
    from the robot's centre (log-uniform), moving at up to 1 m/s in random directions: the nearer rows
    are kept but inactive, the farther ones dropped by the box-redundancy test. "crowded": obstacles of
    radius 0.1–0.4 m on a ring around the robot's centre (angles evenly spread plus jitter), 2 cm–1 m
    clear of the robot disc, static or moving radially away (≤ 0.5 m/s), so u = 0 satisfies every
    barrier row and the QP is feasible.
    """
    r = params.robot
    v_max = r.u_max
    out = []
    for _ in range(k):
        theta = rng.uniform(-np.pi, np.pi)
        state = np.array([0.0, 0.0, theta])
        centre = r.lookahead * np.array([np.cos(theta), np.sin(theta)])
        g_ang = rng.uniform(-np.pi, np.pi)
        goal = np.array([*(rng.uniform(2.0, 6.0) * np.array([np.cos(g_ang), np.sin(g_ang)])),
                         rng.uniform(-np.pi, np.pi)])
        u_ref = rng.uniform(-v_max, v_max)
        if layout == "far":
            radii = rng.uniform(0.2, 0.6, n)
            ang = rng.uniform(-np.pi, np.pi, n)
            dist = np.exp(rng.uniform(np.log(2.0), np.log(50.0), n))
            heading = rng.uniform(-np.pi, np.pi, n)
            speed = rng.uniform(0.0, 1.0, n)
            vel = speed[:, None] * np.column_stack((np.cos(heading), np.sin(heading)))
        elif layout == "crowded":
            radii = rng.uniform(0.1, 0.4, n)
            ang = 2 * np.pi * np.arange(n) / n + rng.uniform(-np.pi / n, np.pi / n, n)
            dist = r.radius + radii + rng.uniform(0.02, 1.0, n)
            speed = np.where(rng.random(n) < 0.5, 0.0, rng.uniform(0.0, 0.5, n))
            vel = speed[:, None] * np.column_stack((np.cos(ang), np.sin(ang)))
        else:
            raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
        pos = centre + dist[:, None] * np.column_stack((np.cos(ang), np.sin(ang)))
        out.append(Step(state, goal, pos, vel, radii, u_ref))
    return out
