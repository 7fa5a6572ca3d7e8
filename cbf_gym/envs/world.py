"""The environment's world: one episode's state, the geometry derived from it, and its step.

:class:`World` holds one episode: the robot, the goal, the :class:`~cbf_gym.world.obstacles.ObstacleSet`,
the walls and the geometry derived from them, as one-world (N = 1) arrays stepped by the vector env's own
compiled kernels (:mod:`cbf_gym.envs.step_kernels`: arc, geometry, during-step sweep, observation), so the
single env and world i of the vector env run one implementation. The obstacles move by their set's rule
(which also runs user-defined motion models). Where scenes come from is :mod:`cbf_gym.envs.scene_source`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.engine import OneWorld
from cbf_gym.control.predict import motion_hints
from cbf_gym.core.certificates import Walls
from cbf_gym.core.dynamics import wrap_angle
from cbf_gym.envs.step_kernels import StepKernels
from cbf_gym.params import Params
from cbf_gym.safety_state import SafetyState
from cbf_gym.world._scenario import Scenario
from cbf_gym.world.obstacles import ObstacleSet

if TYPE_CHECKING:
    from cbf_gym.envs.observation import ObservationLayout

__all__ = ["World"]


def _read_only(arr: NDArray[np.float64]) -> NDArray[np.float64]:
    arr.setflags(write=False)
    return arr


class World:
    """One episode's state and the geometry derived from it (rebuilt at every reset).

    Args:
        scene: The episode's scene.
        params: All parameters.
        layout: The observation layout.
    """

    def __init__(self, scene: Scenario, params: Params, layout: ObservationLayout) -> None:
        r = params.robot
        self.scene = scene
        self.params = params
        self.layout = layout
        self.lookahead, self.radius, self.dt = r.lookahead, r.radius, params.sim.dt
        self.obstacles = ObstacleSet(scene.obstacles, dt=self.dt)  # motion sampled at the control rate
        self.n = len(self.obstacles)
        self.rsum = self.obstacles.radii + r.radius  # [m] centre distance at contact
        self.hints = motion_hints(self.obstacles.obstacles)  # what a predictor may know (speeds, boxes, rebound)
        self.goal = _read_only(np.asarray(scene.goal, dtype=np.float64).copy())
        x, y, th = (float(a) for a in scene.start)
        self.pose = (x, y, wrap_angle(th))  # rear axle (x [m], y [m], θ [rad])
        self.walls: Walls | None = None
        self.box: tuple[float, float, float, float] | None = None
        if scene.arena is not None:
            box = Walls.box(*scene.arena)
            self.walls = Walls(_read_only(box.normals), _read_only(box.offsets))
            self.box = tuple(float(a) for a in scene.arena)  # type: ignore[assignment]
        self.steps = 0
        self.action = (0.0, 0.0)  # physical (v [m/s], ω [rad/s]) of the last step
        ob = self.obstacles
        # One-world arrays for the step kernels: views of the set's live arrays (updated in place), no copies. Writable
        # ones (the kernels only read them), as the vector env's are: both envs then run the same compiled kernels.
        self._pose = np.array([self.pose])
        self._goal2 = self.goal.reshape(1, 3).copy()
        self._z, self._vz = ob.live_arrays()
        self._radii = ob.radii.reshape(1, -1).copy()
        self._rsum2 = self.rsum.reshape(1, -1)
        self._mask = np.ones((1, self.n), dtype=bool)
        self._u = np.zeros((2, 1))  # (v, ω) of the step being taken, as (N,) rows
        self._normalised = np.zeros((1, 2))
        self._no_skip = np.zeros(1, dtype=bool)
        self._kernels = StepKernels(self.dt, self.lookahead, self.radius, self.box, layout.distance, self.walls)
        self._low, self._high = layout.bounds()
        self._obs = np.zeros((1, layout.size), dtype=np.float32)
        self._k = min(layout.k, self.n)
        self._engine_view: OneWorld | None = None
        self._geometry(None)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for name in ("_z", "_vz", "_engine_view"):  # views of the set's arrays: rebuilt, never copies
            state.pop(name)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._z, self._vz = self.obstacles.live_arrays()
        self._engine_view = None

    @property
    def time(self) -> float:
        """Time since the reset [s]."""
        return self.steps * self.dt

    @property
    def state(self) -> NDArray[np.float64]:
        """Rear-axle pose (x [m], y [m], θ [rad]) as a new array."""
        return self._pose[0].copy()

    def step(self, v: float, omega: float, normalised: tuple[float, float]) -> float:
        """Drive (v [m/s], ω [rad/s]) for ``dt``, move the obstacles, and return the swept clearance [m].

        The smallest clearance to any obstacle or wall *during* the step (negative: contact), on the true
        geometry: :meth:`~cbf_gym.envs.step_kernels.StepKernels.geometry`'s sweep.
        """
        pose0 = self._pose.copy()
        u = self._u
        u[0, 0], u[1, 0] = v, omega
        rel0, centre0, wall0 = self._g.rel, self._g.centre, self._g.wall_clearance
        self._kernels.arc(self._pose, u[0], u[1])
        self.pose = tuple(self._pose[0].tolist())
        self.action = (v, omega)
        self._normalised[0] = normalised
        self.steps += 1
        self.obstacles.step(self.dt)
        return float(self._geometry((pose0, u[0], u[1], rel0, centre0, wall0, self._no_skip))[0])

    def _geometry(self, start: tuple[Any, ...] | None) -> NDArray[np.float64]:
        g, best = self._kernels.geometry(self._pose, self._goal2, self._z, self._rsum2, self._radii, self._mask, start)
        self._g = g
        self.centre = complex(g.centre[0])
        self.distance_to_goal = float(g.distance[0])
        self.wall_clearance = float(g.wall_clearance[0])
        return best

    def swept_clearances(self) -> NDArray[np.float64]:
        """Each obstacle's smallest clearance during the last :meth:`step` (M,) [m] (a new array).

        Exact on chords of the relative motion, refined on the arc where the step's contact was undecided (within
        the arc's deviation from its chord, at most ``L·|Δθ|/8``, of another obstacle's value otherwise).
        """
        return self._g.swept[0].copy()

    def start_clearance(self) -> float:
        """Smallest clearance to any obstacle or wall at the current instant [m]."""
        best = float(np.minimum.reduce(self._g.clearance[0])) if self.n else math.inf
        return min(best, self.wall_clearance)

    def observation(self) -> NDArray[np.float32]:
        """The flat observation (a new array)."""
        self._kernels.observe(self._obs, self._pose, self._goal2, self._normalised, self._vz, self._radii, self._mask,
                              self._k, self._low, self._high)
        return self._obs[0].copy()

    def safety_state(self) -> SafetyState:
        """A read-only snapshot."""
        return SafetyState.unchecked(
            time=self.time, robot=_read_only(self.state), goal=self.goal,
            robot_radius=self.radius, lookahead=self.lookahead,
            obstacle_positions=_read_only(self.obstacles.positions),
            obstacle_velocities=_read_only(self.obstacles.velocities),
            obstacle_radii=self.obstacles.radii, previous_action=_read_only(np.array(self.action)),
            walls=self.walls, v_max=self.params.robot.v_max, omega_max=self.params.robot.omega_max,
            dt=self.dt, obstacle_speeds=self.hints[0], obstacle_boxes=self.hints[1], obstacle_rebound=self.hints[2],
        )

    def engine_view(self) -> OneWorld:
        """This world as a one-world batch for the filter engine: views of the live arrays, no copies.

        The same numbers as :meth:`safety_state`, for the filter's hot path; valid until the next step.
        """
        view = self._engine_view
        if view is None:  # the pose and obstacle arrays are updated in place: their views are built once
            ob = self.obstacles
            robot = self._pose[0]  # a view of the live pose,
            robot.setflags(write=False)  # read-only as a SafetyBatch's: the same compiled kernels as the vector face's
            view = self._engine_view = OneWorld(robot, ob.z.view(np.float64).reshape(-1, 2),
                                                ob.vz.view(np.float64).reshape(-1, 2), ob.radii, self.walls,
                                                *self.hints, goal=self.goal)
        return view

    def snapshot_positions(self) -> tuple[complex, NDArray[np.complex128]]:
        """Robot centre and obstacle centres now (for the renderer's trails) [m]."""
        return self.centre, self.obstacles.z.copy()
