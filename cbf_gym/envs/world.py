"""The environment's world: one episode's state, the geometry derived from it, and its hot loop.

:class:`World` holds one episode: the robot, the goal, the :class:`~cbf_gym.world.obstacles.ObstacleSet`,
the walls and the geometry derived from them, kept in preallocated complex arrays so that a step costs
a few numpy operations. Where scenes come from is :mod:`cbf_gym.envs.scene_source`.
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
from cbf_gym.envs.observation import N_HEAD, OBSTACLE_FEATURES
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
        contained: The scene keeps every obstacle and the goal inside its arena, whose diagonal is the
            observation range (a random scene): while the robot centre is inside too, every entry is
            within its bounds and clipping is skipped.
    """

    def __init__(self, scene: Scenario, params: Params, layout: ObservationLayout, contained: bool = False) -> None:
        r = params.robot
        self.scene = scene
        self.params = params
        self.layout = layout
        self.contained = contained and scene.arena is not None
        self.lookahead, self.radius, self.dt = r.lookahead, r.radius, params.sim.dt
        self.obstacles = ObstacleSet(scene.obstacles, dt=self.dt)  # motion sampled at the control rate
        self.n = len(self.obstacles)
        self.rsum = self.obstacles.radii + r.radius  # [m] centre distance at contact
        self.hints = motion_hints(self.obstacles.obstacles)  # what a predictor may know (speeds, boxes, rebound)
        self.goal = _read_only(np.asarray(scene.goal, dtype=np.float64).copy())
        self._goal = (float(self.goal[0]), float(self.goal[1]), float(self.goal[2]))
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
        self.normalised = (0.0, 0.0)
        # [m] bound on how far any obstacle moves relative to the world in one step
        self.obstacle_travel = self.obstacles.max_speed * self.dt
        # Obstacle features, one column per obstacle: relative position, velocity, radius + 1j·mask.
        # Two buffers alternate, so the previous step's relative positions stay valid for the sweep.
        self._buffers = [np.zeros((3, self.n), dtype=np.complex128) for _ in range(2)]
        for buf in self._buffers:
            buf[2] = self.obstacles.radii + 1j
        self._current = 0
        self._low, self._high = layout.bounds()
        self._obs = np.zeros(layout.size, dtype=np.float32)
        self._k = min(layout.k, self.n)
        self._make_views()
        self.update_geometry()

    def _make_views(self) -> None:
        self._engine_view: OneWorld | None = None
        self._obs_obstacles = self._obs[N_HEAD:N_HEAD + OBSTACLE_FEATURES * self._k].reshape(self._k, 3, 2)
        self.features = self._buffers[self._current]
        self.rel = self.features[0]

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for name in ("_obs_obstacles", "features", "rel", "_engine_view"):  # views: rebuilt, never pickled as copies
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._make_views()

    @property
    def time(self) -> float:
        """Time since the reset [s]."""
        return self.steps * self.dt

    @property
    def state(self) -> NDArray[np.float64]:
        """Rear-axle pose (x [m], y [m], θ [rad]) as a new array."""
        return np.array(self.pose)

    def move_robot(self, pose: list[float], action: tuple[float, float],
                   normalised: tuple[float, float]) -> None:
        """Set the robot's new pose (θ wrapped) and the action that got it there."""
        self.pose = (pose[0], pose[1], wrap_angle(pose[2]))
        self.action, self.normalised = action, normalised
        self.steps += 1

    def update_geometry(self) -> None:
        """Recompute centre, relative obstacle positions, clearances and goal distance."""
        x, y, th = self.pose
        self.cos, self.sin = c, s = math.cos(th), math.sin(th)
        self.centre = centre = complex(x + self.lookahead * c, y + self.lookahead * s)
        self._current ^= 1
        self.features = f = self._buffers[self._current]
        self.rel = rel = f[0]  # [m] obstacle centres relative to the robot centre (a view)
        np.subtract(self.obstacles.z, centre, out=rel)
        f[1] = self.obstacles.vz
        self.clearance = np.abs(rel) - self.rsum
        self.order = self.clearance.argsort(kind="stable")  # obstacles, nearest first (ties: lower index first)
        self.distance_to_goal = math.hypot(self._goal[0] - x, self._goal[1] - y)
        if self.box is not None:
            x0, x1, y0, y1 = self.box
            cx, cy, r = centre.real, centre.imag, self.radius
            self.walls4 = (x1 - cx - r, cx - x0 - r, y1 - cy - r, cy - y0 - r)
            self.wall_clearance = min(self.walls4)
        else:
            d = self.layout.distance
            self.walls4 = (d, d, d, d)
            self.wall_clearance = math.inf

    def obstacle_sweep_min(self, rel0: NDArray[np.complex128], robot_travel: float) -> float:
        """Smallest clearance to any obstacle during the step just taken, on chords [m].

        Every obstacle moved on the straight chord from its start to its end position (sampled
        motion), so this is exact for straight driving and within the arc's deviation from its chord
        when turning. The
        obstacles are visited nearest first (by clearance at the step's end): an obstacle's
        clearance during the step is at least its end value less its relative travel, at most
        ``robot_travel`` plus the fastest obstacle's travel, so the walk stops as soon as the next
        end value minus that bound cannot beat the best found.

        Args:
            rel0: Relative positions at the step's start, complex (N,) [m].
            robot_travel: Length of the robot centre's path in the step [m].
        """
        if not self.n:
            return math.inf
        travel = robot_travel + self.obstacle_travel
        clearance, rel, rsum = self.clearance, self.rel, self.rsum
        best = math.inf
        for i in self.order.tolist():
            if float(clearance[i]) - travel >= best:
                break
            a = complex(rel0[i])
            b = complex(rel[i]) - a
            bb = b.real * b.real + b.imag * b.imag
            tau = min(1.0, max(0.0, -(a.real * b.real + a.imag * b.imag) / bb)) if bb > 0.0 else 0.0
            best = min(best, abs(a + tau * b) - float(rsum[i]))
        return best

    def start_clearance(self) -> float:
        """Smallest clearance to any obstacle or wall at the current instant [m]."""
        best = float(np.minimum.reduce(self.clearance)) if self.n else math.inf
        return min(best, self.wall_clearance)

    def observation(self) -> NDArray[np.float32]:
        """The flat observation (a new array)."""
        obs = self._obs
        x, y, th = self.pose
        gx, gy, gth = self._goal
        c, s = self.cos, self.sin
        dx, dy = gx - x, gy - y
        obs[:N_HEAD] = (c * dx + s * dy, c * dy - s * dx, wrap_angle(gth - th),
                    self.normalised[0], self.normalised[1], c, s, *self.walls4)
        k = self._k
        if k:
            near = self.features.take(self.order[:k], axis=1)  # (3, k), nearest first
            near[:2] *= complex(c, -s)  # position and velocity into the robot frame
            block = self._obs_obstacles  # (k, 3 features, 2 parts) view of the observation
            block[:, :, 0] = near.real.T
            block[:, :, 1] = near.imag.T
        if not (self.contained and self.wall_clearance >= -self.radius):
            np.minimum(obs, self._high, out=obs)
            np.maximum(obs, self._low, out=obs)
        return obs.copy()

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
        if view is None:  # the obstacle arrays are updated in place: their views are built once per episode
            ob = self.obstacles
            view = self._engine_view = OneWorld(np.array(self.pose), ob.z.view(np.float64).reshape(-1, 2),
                                                ob.vz.view(np.float64).reshape(-1, 2), ob.radii, self.walls,
                                                *self.hints)
        view.robot = np.array((self.pose,))
        return view

    def snapshot_positions(self) -> tuple[complex, NDArray[np.complex128]]:
        """Robot centre and obstacle centres now (for the renderer's trails) [m]."""
        return self.centre, self.obstacles.z.copy()
