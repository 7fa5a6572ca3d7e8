"""Unicycle navigation among moving circular obstacles: the Gymnasium environment."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from cbf_gym.control.engine import OneWorld
from cbf_gym.core.inputs import clipped_action
from cbf_gym.core.step_info import StepInfo
from cbf_gym.envs.observation import N_HEAD, OBSTACLE_FEATURES, ObservationLayout
from cbf_gym.envs.render_host import RenderHost
from cbf_gym.envs.scene_source import SceneSource, resolve_scene
from cbf_gym.envs.world import World
from cbf_gym.params import Params, SimParams
from cbf_gym.safety_state import SafetyState

__all__ = ["UnicycleNavEnv"]

_TRAIL_SECONDS = 4.0  # [s] length of the fading trails drawn by the renderer


def _finite_weight(value: float, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return float(value)


class UnicycleNavEnv(RenderHost, gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    r"""Drive a unicycle robot to a goal among moving circular obstacles (and, optionally, walls).

    ## Description

    The robot of Huang et al. (Sections II–IV of the paper in ``shared/paper``): a unicycle whose
    state is the rear-axle pose (x, y, θ), with a disc of radius r (0.25 m by default) whose centre
    lies l (0.15 m) ahead of the rear axle. It must reach the goal pose's position while avoiding circular
    obstacles that are static, move at constant velocity, follow waypoints or bounce inside the
    arena. The environment integrates the exact zero-order-hold arc (``control.plan_geometry.arc``) and
    detects collisions on the true geometry *during* each step (robot centre circle against each
    obstacle circle, closed-form closest approach on chords, refined near contact), so a fast
    pass-through is never missed. It owns the world; a safety filter reads it through
    :meth:`safety_state`. All physical numbers come from ``params`` (:class:`~cbf_gym.params.Params`).

    Obstacle motion is *sampled at the control rate*: over each step every obstacle moves in a
    straight line, ``z(t0 + τ) = z(t0) + ż(t0)·τ`` for τ ∈ [0, dt], at the velocity ż(t0) that
    :meth:`safety_state` (and the observation) reported at the step's start; velocities change only
    at step boundaries. Why: the safety filter's time-varying CBF uses ∂h/∂t = −2Δ·ż_i with ż_i read at
    the step's start, which is exact only if each obstacle holds that velocity over the step; a world
    whose obstacles change velocity mid-step violates that, and the robot can be hit although every QP
    was feasible. So a bounce off a wall, a waypoint corner, a reversal or a stop never falls inside a
    step: the step that would cross it is shortened (same direction, lower speed) to end exactly on
    the event point, and the new velocity applies from the next step (see
    :mod:`cbf_gym.world.obstacles`). The paper's moving obstacles (3.2 m and 4.7 m at 0.5 m/s, dt = 0.1 s)
    take whole steps only and are unaffected.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: a normalised (v, ω). It is clipped to [-1, 1] and scaled to
    v ∈ [-v_max, v_max] [m/s], ω ∈ [-ω_max, ω_max] [rad/s]. A NaN or infinite action, or one of
    the wrong shape, raises ``ValueError`` and leaves the state untouched.

    ## Observation Space

    A flat ``Box(float32)`` of size 11 + 6·K (K = ``k_nearest``) with finite bounds; "robot frame" is
    x forward, y to the left. D is the observation range (the arena diagonal; for open scenes the
    diagonal of the scene's bounding box padded by 5 m), S = max(largest obstacle speed, v_max)
    and R = max(largest obstacle radius, robot radius). Values outside the bounds are clipped.

    | Index       | Observation                                                       | Min  | Max |
    |-------------|-------------------------------------------------------------------|------|-----|
    | 0, 1        | goal position relative to the rear axle, robot frame [m]          | -D   | D   |
    | 2           | heading error wrap(θ_goal − θ) [rad]                              | -π   | π   |
    | 3, 4        | previous action, normalised (v/v_max, ω/ω_max)                    | -1   | 1   |
    | 5, 6        | heading cos θ, sin θ                                              | -1   | 1   |
    | 7 … 10      | clearance of the robot disc to the walls x_max, x_min, y_max,     | -D   | D   |
    |             | y_min [m] (D in an open scene)                                    |      |     |
    | 11 + 6k …   | k-th nearest obstacle (by clearance), k = 0 … K−1:                |      |     |
    |   + 0, 1    | centre relative to the robot centre, robot frame [m]              | -D   | D   |
    |   + 2, 3    | velocity in the robot frame [m/s]                                 | -S   | S   |
    |   + 4       | radius [m]                                                        | 0    | R   |
    |   + 5       | mask: 1 for an obstacle, 0 for padding (all six entries 0)        | 0    | 1   |

    ## Rewards

    Per step: ``progress_weight · (d_before − d_after)`` (d the rear axle's distance to the goal
    [m]) − ``time_penalty``, plus ``success_reward`` on arrival and − ``collision_penalty`` on a
    collision step. ``info`` carries ``cost`` (1.0 on a collision step, else 0.0; Safety-Gymnasium's
    convention), ``collision`` (= ``min_clearance < 0``), ``is_success``, ``min_clearance``
    (smallest signed distance between the robot disc and any obstacle disc or wall *during* the step
    [m]: exact when driving straight, within L·|ω·dt|/8 ≤ 4 mm when turning, 10 µm near contact;
    ``inf`` with neither), ``distance_to_goal`` [m] and ``time`` [s]. The reward is a Python float,
    terminated and truncated Python bools.

    ## Starting State

    The scene's start pose, the obstacles at t = 0. Random scenes (``scenario="random"``) are drawn
    from ``np_random`` at every reset with the robot disc at least ``start_clearance`` (0.5 m) from
    every obstacle and ``wall_margin`` from the walls, the goal clear of every obstacle, and the goal
    heading along the start–goal line. Levels (``cbf_gym.world.scene_random.LEVELS``):

    | level | motion                   | obstacles | radius [m] | speed [m/s] | arena [m] | goal tol. [m] |
    |-------|--------------------------|-----------|------------|-------------|-----------|---------------|
    | 0     | static                   | 4         | 0.3–0.6    | 0           | 8 × 8     | 0.3           |
    | 1     | crossing (slow traffic)  | 5         | 0.25–0.5   | 0.2–0.4     | 8 × 8     | 0.3           |
    | 2     | bouncing (dense, faster) | 8         | 0.25–0.5   | 0.5–1.0     | 8 × 8     | 0.3           |

    ## Episode End

    Terminated when the rear axle is within the goal tolerance of the goal without a collision in
    that step (success): ``params.sim.goal_tolerance`` (0.1 m, the paper's) for fixed scenes, the
    level's ``goal_tolerance`` (0.3 m) for random ones, or on a collision if ``terminate_on_collision`` (leaving a
    walled arena is a collision). Truncated by the ``TimeLimit`` of the registration after
    ``params.sim.max_steps`` = t_max/dt steps (300 by default; ``gym.make(..., max_episode_steps=n)``).

    ## Arguments

    * ``scenario``: ``"random"`` (default), ``"static"`` or ``"dynamic"`` (the paper's scenes), a
      :class:`~cbf_gym.world.scenarios.Scenario`, or a plain-data scene mapping (see
      :func:`~cbf_gym.world.scenarios.scene_from_dict`).
    * ``start``, ``goal``, ``obstacles``: a custom scene from plain data, instead of ``scenario``.
    * ``arena``: walls (x_min, x_max, y_min, y_max) [m] for a fixed scene (open without).
    * ``level``, ``n_obstacles``, ``radius_range``, ``max_speed``, ``motion``, ``arena_size``,
      ``goal_tolerance``: the random scenes' level (default 1) and overrides of its fields (``None``
      keeps the level's; see :class:`~cbf_gym.world.scene_random.SceneConfig`).
    * ``k_nearest``: K, the obstacles in the observation (default 4).
    * ``progress_weight`` (1.0), ``success_reward`` (10.0), ``collision_penalty`` (10.0),
      ``time_penalty`` (0.01): the reward terms, all ≥ 0.
    * ``terminate_on_collision``: end the episode on a collision (default ``True``).
    * ``params``: all physical parameters (default: the paper's Table I).
    * ``render_mode``: ``None``, ``"rgb_array"`` or ``"human"``; ``metadata["render_fps"]`` = 1/dt.

    Example:
        >>> import gymnasium as gym
        >>> import cbf_gym
        >>> env = gym.make("cbf_gym/UnicycleNav-v0")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, env.action_space
        ((35,), Box(-1.0, 1.0, (2,), float32))
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> sorted(info)
        ['collision', 'cost', 'distance_to_goal', 'is_success', 'min_clearance', 'time']
        >>> env.unwrapped.safety_state().obstacle_positions.shape
        (5, 2)
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"],
                                          "render_fps": 1.0 / SimParams().dt}

    def __init__(
        self,
        scenario: SceneSource = "random",
        *,
        start: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        obstacles: Sequence[Mapping[str, Any]] | None = None,
        arena: ArrayLike | None = None,
        level: int | None = None,
        n_obstacles: int | None = None,
        radius_range: tuple[float, float] | None = None,
        max_speed: float | None = None,
        motion: str | None = None,
        arena_size: tuple[float, float] | None = None,
        goal_tolerance: float | None = None,
        k_nearest: int = 4,
        progress_weight: float = 1.0,
        success_reward: float = 10.0,
        collision_penalty: float = 10.0,
        time_penalty: float = 0.01,
        terminate_on_collision: bool = True,
        params: Params | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.params = params if params is not None else Params()
        if not isinstance(self.params, Params):
            raise TypeError(f"params must be a Params, got {type(self.params).__name__}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        if isinstance(k_nearest, bool) or not isinstance(k_nearest, (int, np.integer)) or k_nearest < 0:
            raise ValueError(f"k_nearest must be a non-negative integer, got {k_nearest!r}")
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.params.sim.dt}
        self.source = resolve_scene(scenario, self.params.robot, start=start, goal=goal, obstacles=obstacles,
                                    arena=arena, level=level, n_obstacles=n_obstacles,
                                    radius_range=radius_range, max_speed=max_speed, motion=motion,
                                    arena_size=arena_size, goal_tolerance=goal_tolerance)
        self.progress_weight = _finite_weight(progress_weight, "progress_weight")
        self.success_reward = _finite_weight(success_reward, "success_reward")
        self.collision_penalty = _finite_weight(collision_penalty, "collision_penalty")
        self.time_penalty = _finite_weight(time_penalty, "time_penalty")
        self.terminate_on_collision = bool(terminate_on_collision)
        self.layout = ObservationLayout.for_source(self.source, self.params.robot, int(k_nearest))
        self.observation_space = self.layout.space()
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        r, sim = self.params.robot, self.params.sim
        self._dt, self._l, self._r = sim.dt, r.lookahead, r.radius  # [s], [m], [m]
        self._v_max, self._w_max = r.v_max, r.omega_max
        self._tol = self.source.goal_tolerance(self.params)  # [m]
        self._world: World | None = None
        self._renderer: Any = None
        self._window: Any = None
        self._trail: deque[Any] = deque(maxlen=max(2, round(_TRAIL_SECONDS / sim.dt)))

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start an episode (a new random scene for ``scenario="random"``).

        Args:
            seed: Seeds ``np_random``, the only source of randomness.
            options: Unused (accepted for the API).

        Returns:
            The first observation and an info dict with the keys of :meth:`step`'s.
        """
        super().reset(seed=seed)
        self._world = World(self.source.scene(self.np_random), self.params, self.layout)
        self._trail.clear()
        if self.render_mode is not None:
            self._trail.append(self._world.snapshot_positions())
        if self.render_mode == "human":
            self.render()
        w = self._world
        return w.observation(), self._info(False, False, w.start_clearance())

    def step(self, action: NDArray[np.float32]) -> tuple[NDArray[np.float32], SupportsFloat, bool, bool,
                                                          dict[str, Any]]:
        """Apply one normalised action for ``dt``.

        Args:
            action: Normalised (v, ω), shape (2,); clipped to [-1, 1].

        Returns:
            ``(observation, reward, terminated, truncated, info)``; truncated is always ``False`` here
            (the registration's ``TimeLimit`` truncates).

        Raises:
            ValueError: On a NaN/inf action or a wrong shape (the state is left untouched).
        """
        w = self._world if self._world is not None else self._require_world()
        a0, a1 = clipped_action(action)
        before = w.distance_to_goal
        min_clearance = w.step(a0 * self._v_max, a1 * self._w_max, (a0, a1))
        collision = min_clearance < 0.0
        success = w.distance_to_goal < self._tol and not collision
        reward = self._reward(before - w.distance_to_goal, collision, success)
        terminated = self._is_terminated(collision, success)
        if self.render_mode is not None:
            self._trail.append(w.snapshot_positions())
            if self.render_mode == "human":
                self.render()
        return w.observation(), reward, terminated, False, self._info(collision, success, min_clearance)

    # ------------------------------------------------------------------ step template
    def _reward(self, progress: float, collision: bool, success: bool) -> float:
        """Progress toward the goal, minus the time penalty, plus the success bonus / collision penalty."""
        reward = self.progress_weight * progress - self.time_penalty
        if success:
            reward += self.success_reward
        if collision:
            reward -= self.collision_penalty
        return float(reward)

    def _is_terminated(self, collision: bool, success: bool) -> bool:
        """Success, or a collision when ``terminate_on_collision``."""
        return bool(success or (collision and self.terminate_on_collision))

    def _info(self, collision: bool, success: bool, min_clearance: float) -> dict[str, Any]:
        w = self._world
        assert w is not None
        return StepInfo(cost=1.0 if collision else 0.0, collision=bool(collision), is_success=bool(success),
                        min_clearance=float(min_clearance), distance_to_goal=float(w.distance_to_goal), time=w.time)

    # ------------------------------------------------------------------ read-only views
    def safety_state(self) -> SafetyState:
        """A read-only snapshot of the world for safety filters and controllers."""
        return self._require_world().safety_state()

    def engine_view(self) -> OneWorld:
        """The world as the filter engine reads it: the numbers of :meth:`safety_state`, without its copies.

        Views of the live arrays, for the filter's hot path; valid until the next step.
        """
        return self._require_world().engine_view()

    def _require_world(self) -> World:
        if self._world is None:
            raise gym.error.ResetNeeded("call reset() before using the environment")
        return self._world

    # ------------------------------------------------------------------ rendering
    def render(self) -> NDArray[np.uint8] | None:
        """An RGB frame (``"rgb_array"``) or a window update (``"human"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human' "
                            "to the constructor")
            return None
        w = self._require_world()
        return self._present(w.safety_state(), lambda: self.layout.view_bounds(w.scene), list(self._trail), self._tol)

    def close(self) -> None:
        """Close the window, if any (safe to call twice)."""
        self._close_window()

    @property
    def goal_tolerance(self) -> float:
        """Rear-axle distance to the goal that counts as arrival [m]."""
        return self._tol

    @property
    def observation_size(self) -> int:
        """Length of the observation vector (11 + 6·K)."""
        return N_HEAD + OBSTACLE_FEATURES * self.layout.k
