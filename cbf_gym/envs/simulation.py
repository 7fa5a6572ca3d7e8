"""Closed-loop simulation of the paper's controller and its logged trajectory.

:func:`simulate` runs a :class:`~cbf_gym.control.controllers.CLFCBFQP` on a
:class:`~cbf_gym.world.scenarios.Scenario` exactly as the paper does (u_ref = the previous control, exact
zero-order-hold steps of Δt, stop at the goal or at t_max) and returns a :class:`Trajectory`, a plain
data object that :mod:`cbf_gym.viz.plots` draws and the tests check. The world it steps is the env's own
(:class:`~cbf_gym.envs.world.World`, N = 1 of the compiled step kernels): the same arc, obstacle motion and
during-step clearance on the true geometry (the robot disc around its real centre, l ahead of the rear axle)
as :class:`~cbf_gym.envs.unicycle_nav.UnicycleNavEnv`.
"""

from __future__ import annotations

import math

import numpy as np

from cbf_gym.control.controllers import CLFCBFQP, brake_action
from cbf_gym.control.trajectory import Trajectory
from cbf_gym.envs.observation import ObservationLayout, scene_extent
from cbf_gym.envs.world import World
from cbf_gym.params import Params
from cbf_gym.world.scenarios import Scenario

__all__ = ["simulate"]


def simulate(
    scenario: Scenario,
    controller: CLFCBFQP | None = None,
    params: Params | None = None,
    barrier: str = "rear_axle",
) -> Trajectory:
    """Run the paper's closed loop on ``scenario``.

    At each step the QP is solved with u_ref = the previous applied control (zero at t = 0), the
    control is held for Δt and the robot moves on its exact arc; a failed QP brakes. The run stops
    when the rear axle is within ``params.sim.goal_tolerance`` of the goal, or at t_max.

    Args:
        scenario: The scene.
        controller: The controller; default ``CLFCBFQP(params, barrier)``.
        params: Parameters (default: the paper's); ignored when ``controller`` is given.
        barrier: CBF kind for the default controller.

    Returns:
        The logged :class:`Trajectory`.
    """
    if controller is None:
        controller = CLFCBFQP(params, barrier=barrier)
    p = controller.params
    dt = p.sim.dt
    r = p.robot
    controller.reset()
    x0, x1, y0, y1 = scene_extent(scenario)
    world = World(scenario, p, ObservationLayout(0, math.hypot(x1 - x0, y1 - y0), r.v_max, r.radius))
    obstacles = world.obstacles
    n_obs = len(obstacles)
    state = np.asarray(scenario.start, dtype=np.float64).copy()
    goal = np.asarray(scenario.goal, dtype=np.float64)
    u_prev = np.zeros(2)
    states, us, Vs, deltas, hs, clear, obs_pos, statuses, times = [state], [], [], [], [], [], [], [], []
    obs_pos.append(obstacles.positions.copy())
    reached = False
    t_goal = float("nan")
    for k in range(p.sim.max_steps):
        if np.hypot(*(state[:2] - goal[:2])) < p.sim.goal_tolerance:
            reached, t_goal = True, k * dt
            break
        res = controller.solve(state, goal, obstacles.positions, obstacles.velocities, obstacles.radii,
                               u_prev)
        u = res.u if res.ok else brake_action()
        V = controller.clf_terms(state, goal)[0]
        world.step(float(u[0]), float(u[1]), (0.0, 0.0))
        clear.append(world.swept_clearances())
        # the heading as integrated, not wrapped (the trajectory's θ is continuous; the world's is wrapped)
        state = np.array([*world.state[:2], state[2] + float(u[1]) * dt])
        states.append(state)
        us.append(u.copy())
        Vs.append(V)
        deltas.append(res.delta if res.ok else np.nan)
        hs.append(res.h[:n_obs].copy())
        statuses.append(res.status.value)
        times.append(res.solve_time)
        obs_pos.append(obstacles.positions.copy())
        u_prev = u
    else:
        if np.hypot(*(state[:2] - goal[:2])) < p.sim.goal_tolerance:
            reached, t_goal = True, p.sim.max_steps * dt
    T = len(us)
    return Trajectory(
        scenario=scenario.name,
        barrier=controller.barrier,
        t=np.arange(T + 1) * dt,
        states=np.array(states),
        u=np.array(us).reshape(T, 2),
        V=np.array(Vs),
        delta=np.array(deltas),
        h=np.array(hs).reshape(T, n_obs),
        clearance=np.array(clear).reshape(T, n_obs),
        obstacle_positions=np.array(obs_pos).reshape(T + 1, n_obs, 2),
        obstacle_radii=obstacles.radii.copy(),
        status=tuple(statuses),
        solve_time=np.array(times),
        goal=goal.copy(),
        reached=reached,
        time_to_goal=t_goal,
        robot_radius=r.radius,
        lookahead=r.lookahead,
        v_max=r.v_max,
        omega_max=r.omega_max,
    )
