"""N unicycle worlds stepped as one batch of numpy arrays: the native Gymnasium vector environment."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from cbf_gym.control.engine import WorldsView
from cbf_gym.core.certificates import Walls
from cbf_gym.core.inputs import clipped_actions
from cbf_gym.envs.render_host import RenderHost
from cbf_gym.envs.step_kernels import StepKernels
from cbf_gym.envs.unicycle_nav import _TRAIL_SECONDS, UnicycleNavEnv
from cbf_gym.envs.vector_hints import MotionHintRows
from cbf_gym.envs.vector_scenes import StagedScenes
from cbf_gym.params import SimParams
from cbf_gym.safety_state import SafetyBatch, SafetyState
from cbf_gym.world._scenario import Scenario
from cbf_gym.world.batched_motion import BatchedMotion
from cbf_gym.world.obstacle_set import ObstacleSet
from cbf_gym.world.scene_random import SceneDraw

__all__ = ["UnicycleNavVectorEnv"]

INFO_KEYS = ("cost", "collision", "is_success", "min_clearance", "distance_to_goal", "time")


def _frozen(arr: NDArray[Any]) -> NDArray[Any]:
    arr.setflags(write=False)
    return arr


class UnicycleNavVectorEnv(RenderHost, VectorEnv[NDArray[np.float32], NDArray[np.float32], NDArray[Any]]):
    r"""N copies of :class:`~cbf_gym.envs.unicycle_nav.UnicycleNavEnv` in one set of numpy arrays.

    The same task, spaces, rewards, costs and episode ends as the single env (see its docstring), for
    ``num_envs`` worlds at once: robots (N,), obstacles (N, M) padded with a mask, one numpy pass per step for
    the exact arc step, the sampled obstacle motion of every built-in model (:mod:`cbf_gym.world.batched_motion`),
    the during-step collision sweep against obstacles and walls, rewards, costs and observations. The arc
    step, the geometry with the sweep and the observation are the single env's own compiled loops over worlds
    (numba, :mod:`cbf_gym.envs.step_kernels`), the obstacle motion :mod:`cbf_gym.world.motion_compiled`
    (seconds to compile on the first call in a fresh environment, cached on disk after). A fixed scene with
    user-defined motion models (:class:`~cbf_gym.world.obstacles.MotionModel` subclasses, which no kernel knows)
    runs too: each world's own :class:`~cbf_gym.world.obstacles.ObstacleSet` moves its obstacles in Python, one
    set step per world and step (slower: measure with ``benchmarks/bench_vector.py``), the rest stays compiled.

    **Same semantics as the single env.** World i, reset with ``seed=s``, is the single env reset with
    ``seed=s + i`` (one generator per world; scenes are drawn only at resets, from the single env's own
    scene code): for the same actions it yields the same states, rewards, costs, terminations,
    truncations and infos to rounding (the tests check 1e-9; observations are float32).

    Gymnasium 1.x vector conventions, as ``CartPoleVectorEnv``: batch on axis 0; next-step autoreset
    (``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP``): a world that terminated or was truncated
    is reset inside the *next* ``step``, which ignores its action and returns its first observation with
    reward 0, ``terminated``/``truncated`` ``False`` and the reset info. Truncation is the single env's
    ``TimeLimit``: after ``max_episode_steps`` steps (default ``params.sim.max_steps`` = 300).
    Info is a dict of arrays with ``_key`` masks (every key, every world, every step), the single env's keys.

    Action space ``Box(-1, 1, (N, 2), float32)``: normalised (v, ω) per world, clipped and scaled as in the
    single env; a wrong shape or a NaN/inf raises ``ValueError`` before anything moves. Safety filters read
    :meth:`safety_batch` (a padded, read-only :class:`~cbf_gym.safety_state.SafetyBatch`).

    Args:
        num_envs: Number of worlds N, ≥ 1.
        scenario: As the single env's.
        max_episode_steps: Steps before truncation (``gym.make_vec`` passes the registration's).
        **kwargs: Every other keyword of :class:`~cbf_gym.envs.unicycle_nav.UnicycleNavEnv` (``level``,
            ``start``/``goal``/``obstacles``, ``params``, ``k_nearest``, reward weights, ``render_mode``…),
            validated by it.

    Example:
        >>> import gymnasium as gym
        >>> import cbf_gym
        >>> envs = gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=3, vectorization_mode="vector_entry_point")
        >>> obs, info = envs.reset(seed=0)
        >>> obs.shape, envs.action_space.shape
        ((3, 35), (3, 2))
        >>> obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        >>> reward.shape, info["min_clearance"].shape, bool(info["_cost"].all())
        ((3,), (3,), True)
        >>> envs.unwrapped.safety_batch().obstacle_positions.shape
        (3, 5, 2)
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 1.0 / SimParams().dt,
                                          "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, scenario: Any = "random", *, max_episode_steps: int | None = None,
                 **kwargs: Any) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self._single = single = UnicycleNavEnv(scenario, **kwargs)  # validates every argument, as the single env
        self.params, self.source, self.layout = single.params, single.source, single.layout
        if max_episode_steps is None:
            max_episode_steps = self.params.sim.max_steps
        if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)) \
                or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be a positive integer, got {max_episode_steps!r}")
        self.num_envs = n = int(num_envs)
        self.max_episode_steps = int(max_episode_steps)
        self.render_mode = single.render_mode
        self.metadata = {**type(self).metadata, "render_fps": single.metadata["render_fps"]}
        self.single_observation_space = single.observation_space
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        r, sim = self.params.robot, self.params.sim
        self._dt, self._l, self._r = sim.dt, r.lookahead, r.radius  # [s], [m], [m]
        self._v_max, self._w_max = r.v_max, r.omega_max
        self._tol = single.goal_tolerance  # [m]
        self._weights = (single.progress_weight, single.time_penalty, single.success_reward, single.collision_penalty)
        self._terminate_on_collision = single.terminate_on_collision
        self._low, self._high = self.layout.bounds()
        arena = self.source.arena
        self._box = None if arena is None else tuple(float(a) for a in arena)
        self._walls = None if arena is None else Walls.box(*arena)
        self._wall_views: tuple[NDArray[Any], ...] | None = None  # engine_view's walls, built once
        self._view_source: tuple[NDArray[Any], ...] | None = None  # the arrays engine_view's cached view reads
        self._view: WorldsView | None = None
        m = len(self.source.fixed.obstacles) if self.source.fixed is not None else self.source.config.n_obstacles  # type: ignore[union-attr]
        self._motion = BatchedMotion(n, m, self._dt)
        fixed = self.source.fixed
        # User-defined motion models have no compiled kernel: each world's own set moves them (the Python path).
        self._external: list[ObstacleSet] = []
        if fixed is not None and ObstacleSet(fixed.obstacles, dt=self._dt).has_user_models:
            self._external = [ObstacleSet(fixed.obstacles, dt=self._dt) for _ in range(n)]
        self._kernels = StepKernels(self._dt, self._l, self._r, self._box, self.layout.distance, self._walls)
        self._rngs: list[np.random.Generator] = []  # one per world, made by the first reset
        self._scenes: list[Scenario | SceneDraw | None] = [None] * n  # random scenes as drawn
        self._staged = StagedScenes(n, m, self._dt, self.source)  # each world's next episode start
        self._hints = MotionHintRows(n, m)  # what a predictor may know: speeds, boxes, rebound (as World's)
        self.pose = np.zeros((n, 3))  # rear axles (x [m], y [m], θ [rad], θ wrapped)
        self.goal = np.zeros((n, 3))
        self.action = np.zeros((n, 2))  # physical (v [m/s], ω [rad/s]) of the last step
        self.normalised = np.zeros((n, 2))
        self.steps = np.zeros(n, dtype=np.int64)
        self.prev_done = np.zeros(n, dtype=bool)
        self._obs = np.zeros((n, self.layout.size), dtype=np.float32)
        self._ready = False
        self._rsum = np.zeros((n, m))
        self._renderer: Any = None
        self._window: Any = None
        self._trail: deque[Any] = deque(maxlen=max(2, round(_TRAIL_SECONDS / sim.dt)))

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Reset every world (world i seeded ``seed + i``, or ``seed[i]`` for a sequence).

        Args:
            seed: ``None`` (fresh entropy per world), an int, or one seed (or ``None``) per world.
            options: ``{"reset_mask": bool array (N,)}`` resets only those worlds; otherwise unused.

        Returns:
            Observations (N, 11 + 6·K) and the info dict of arrays (the step's keys).
        """
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            super().reset(seed=int(seed))
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed must be None, an int or {n} seeds, got {len(seeds)}")
        mask = np.ones(n, dtype=bool)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},) with a True entry")
        if not self._ready and not mask.all():
            raise ValueError("the first reset must reset every world")
        rows = np.flatnonzero(mask)
        if not self._ready:
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
            reseeded = np.arange(n)
        else:
            reseeded = np.array([i for i in rows.tolist() if seeds[i] is not None], dtype=np.intp)
            for i in reseeded.tolist():
                self._rngs[i] = seeding.np_random(seeds[i])[0]
        self._staged.invalidate(reseeded)  # their next scenes come from the new generators
        self._reset_rows(rows)
        self._ready = True
        self.prev_done[rows] = False
        self._geometry()
        start = self._start_clearance()
        if mask[0]:  # world 0 (the rendered one) starts an episode: its trail restarts
            self._after_step()
        obs = self._observation()
        zero = np.zeros(n, dtype=bool)
        return obs, self._info(zero, zero, start)

    def step(self, actions: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float64],
                                                          NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Apply one normalised action per world for ``dt`` (worlds done at the last step are reset instead).

        Args:
            actions: Normalised (v, ω) per world, shape (N, 2); clipped to [-1, 1].

        Returns:
            ``(observations, rewards, terminated, truncated, info)``, batch on axis 0.

        Raises:
            ValueError: A wrong shape or a NaN/inf entry (nothing moves).
            gymnasium.error.ResetNeeded: Before the first :meth:`reset`.
        """
        if not self._ready:
            raise gym.error.ResetNeeded("call reset() before using the environment")
        a = clipped_actions(actions, self.num_envs)
        v, w = a[:, 0] * self._v_max, a[:, 1] * self._w_max
        pose0 = self.pose.copy()
        rel0, centre0, wall0, before = self._rel, self._centre, self._wall_clearance, self._distance
        self._arc(v, w)
        self.action[:, 0], self.action[:, 1] = v, w
        self.normalised[:] = a
        self.steps += 1
        self._advance()
        resets = np.flatnonzero(self.prev_done)
        if resets.size:
            self._reset_rows(resets)
        best = self._geometry_swept((pose0, v, w, rel0, centre0, wall0, self.prev_done))
        collision = best < 0.0
        success = (self._distance < self._tol) & ~collision
        pw, tp, sr, cp = self._weights
        reward = pw * (before - self._distance) - tp
        reward = reward + np.where(success, sr, 0.0) - np.where(collision, cp, 0.0)
        terminated = success | (collision & self._terminate_on_collision)
        truncated = self.steps >= self.max_episode_steps
        if resets.size:
            best[resets] = self._start_clearance()[resets]
            reward[resets] = 0.0
            for arr in (collision, success, terminated, truncated):
                arr[resets] = False
        self.prev_done = terminated | truncated
        self._after_step()
        return self._observation(), reward, terminated, truncated, self._info(collision, success, best)

    # ------------------------------------------------------------------ resets
    def _reset_rows(self, rows: NDArray[np.intp]) -> None:
        """New episodes for ``rows``: scenes drawn from each world's own generator, as the single env's reset."""
        if rows.size and rows[0] == 0:
            self._trail.clear()
        staged = self._staged  # each world's next scene, drawn ahead in bulk (see StagedScenes)
        for i, scene in zip(rows.tolist(), staged.take(self._rngs, rows), strict=True):
            self._scenes[i] = scene
        self.pose[rows], self.goal[rows] = staged.pose[rows], staged.goal[rows]
        self._motion.copy_same_rows(rows, staged.motion)
        for i in rows.tolist() if self._external else ():
            self._external[i].reset()
        self._hints.copy_same_rows(rows, staged.hints)
        self.action[rows] = 0.0
        self.normalised[rows] = 0.0
        self.steps[rows] = 0
        self._refresh_rows(rows)

    # ------------------------------------------------------------------ step template
    def _arc(self, v: NDArray[np.float64], w: NDArray[np.float64]) -> None:
        """Robots one step along their arcs (in place)."""
        self._kernels.arc(self.pose, v, w)

    def _advance(self) -> None:
        """Obstacles one step (sampled motion, events; user-defined models by their worlds' sets)."""
        self._motion.step()
        for i, obstacles in enumerate(self._external):
            obstacles.step(self._dt)
            self._motion.write_external(i, obstacles)

    def _geometry(self) -> None:
        """Centre, relative obstacle positions, clearances, goal distance and wall clearances (as World's)."""
        self._geometry_swept(None)

    def _geometry_swept(self, start: tuple[Any, ...] | None) -> NDArray[np.float64]:
        """The geometry; given the step's start (see :meth:`StepKernels.geometry`), the step's sweep [m]."""
        m = self._motion
        g, best = self._kernels.geometry(self.pose, self.goal, m.z, self._rsum, m.radii, m.mask, start)
        self._cos, self._sin, self._centre, self._rel = g.cos, g.sin, g.centre, g.rel
        self._clearance, self._distance, self._walls4 = g.clearance, g.distance, g.walls4
        self._wall_clearance = g.wall_clearance
        return best

    def _start_clearance(self) -> NDArray[np.float64]:
        """Smallest clearance to any obstacle or wall now [m]."""
        return np.minimum(self._clearance.min(axis=1, initial=math.inf), self._wall_clearance)

    def _observation(self) -> NDArray[np.float32]:
        m = self._motion
        self._kernels.observe(self._obs, self.pose, self.goal, self.normalised, m.vz, m.radii, m.mask,
                              min(self.layout.k, m.m), self._low, self._high)
        return self._obs.copy()

    def _refresh_rows(self, rows: NDArray[np.intp]) -> None:
        """Per-world constants that change only at resets: the contact distances."""
        m = self._motion
        if self._rsum.shape != m.mask.shape:  # the obstacle arrays grew: every row anew
            self._rsum = np.zeros(m.mask.shape)
            rows = np.arange(self.num_envs)
        mask, radii = m.mask[rows], m.radii[rows]
        self._rsum[rows] = np.where(mask, radii + self._r, -math.inf)  # [m] centre distance at contact

    def _info(self, collision: NDArray[np.bool_], success: NDArray[np.bool_],
              min_clearance: NDArray[np.float64]) -> dict[str, Any]:
        values = {"cost": collision.astype(np.float64), "collision": collision.copy(), "is_success": success.copy(),
                  "min_clearance": np.asarray(min_clearance, dtype=np.float64),
                  "distance_to_goal": self._distance.copy(), "time": self.steps * self._dt}
        info: dict[str, Any] = {}
        every = np.ones(self.num_envs, dtype=bool)
        for key in INFO_KEYS:
            info[key] = values[key]
            info[f"_{key}"] = every.copy()
        return info

    def _after_step(self) -> None:
        if self.render_mode is not None:
            self._trail.append((complex(self._centre[0]), self._motion.z[0, self._motion.mask[0]].copy()))
            if self.render_mode == "human":
                self.render()

    # ------------------------------------------------------------------ read-only views
    def safety_batch(self) -> SafetyBatch:
        """The N worlds' snapshot for batched safety filters (padded, masked, read-only copies)."""
        if not self._ready:
            raise gym.error.ResetNeeded("call reset() before using the environment")
        m, n = self._motion, self.num_envs
        speeds, boxes, rebound = self._hints.frozen_copies()
        pos = m.z.view(np.float64).reshape(n, m.m, 2).copy()
        vel = m.vz.view(np.float64).reshape(n, m.m, 2).copy()
        normals, offsets, wmask = self._wall_arrays()
        return SafetyBatch(
            time=_frozen(self.steps * self._dt), robot=_frozen(self.pose.copy()), goal=_frozen(self.goal.copy()),
            robot_radius=self._r, lookahead=self._l, obstacle_positions=_frozen(pos),
            obstacle_velocities=_frozen(vel), obstacle_radii=_frozen(m.radii.copy()),
            obstacle_mask=_frozen(m.mask.copy()), previous_action=_frozen(self.action.copy()),
            wall_normals=_frozen(normals), wall_offsets=_frozen(offsets), wall_mask=_frozen(wmask),
            v_max=self._v_max, omega_max=self._w_max, dt=self._dt,
            obstacle_speeds=speeds, obstacle_boxes=boxes, obstacle_rebound=rebound)

    def _wall_arrays(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Every world's walls as fresh (N, W, 2) normals, (N, W) offsets and (N, W) mask (W = 4, or 0 without)."""
        n = self.num_envs
        if self._walls is None:
            return np.zeros((n, 0, 2)), np.zeros((n, 0)), np.zeros((n, 0), dtype=bool)
        return (np.broadcast_to(self._walls.normals, (n, 4, 2)).copy(),
                np.broadcast_to(self._walls.offsets, (n, 4)).copy(), np.ones((n, 4), dtype=bool))

    def engine_view(self) -> WorldsView:
        """The N worlds as the filter engine reads them: read-only views of the live arrays, without copies.

        The numbers of :meth:`safety_batch` for the filter's hot path (``VectorSafetyFilter``). The views follow
        the arrays the env steps in place, so one view serves every step; it is built again only when a reset has
        reallocated those arrays (more obstacles than before).
        """
        if not self._ready:
            raise gym.error.ResetNeeded("call reset() before using the environment")
        m, h = self._motion, self._hints
        src = self._view_source
        if (src is not None and src[0] is m.z and src[1] is m.vz and src[2] is m.radii and src[3] is m.mask
                and src[4] is h.speeds and src[5] is h.boxes and src[6] is h.rebound):
            return self._view
        n, walls = self.num_envs, self._wall_views
        if walls is None:
            walls = self._wall_views = tuple(_frozen(w) for w in self._wall_arrays())
        self._view_source = (m.z, m.vz, m.radii, m.mask, h.speeds, h.boxes, h.rebound)
        self._view = WorldsView(_frozen(self.pose.view()), _frozen(self.goal.view()),
                                _frozen(m.z.view(np.float64).reshape(n, m.m, 2)),
                                _frozen(m.vz.view(np.float64).reshape(n, m.m, 2)), _frozen(m.radii.view()),
                                _frozen(m.mask.view()), *walls, *self._hints.views())
        return self._view

    def safety_state(self, i: int) -> SafetyState:
        """World ``i``'s snapshot as a single :class:`~cbf_gym.safety_state.SafetyState`."""
        return self.safety_batch().state(i)

    # ------------------------------------------------------------------ rendering
    def render(self) -> NDArray[np.uint8] | None:
        """World 0 as an RGB frame (``"rgb_array"``) or a window update (``"human"``)."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if not self._ready or self._scenes[0] is None:
            raise gym.error.ResetNeeded("call reset() before rendering")
        scene = self._scenes[0]
        scenario = (lambda: scene.scenario()) if isinstance(scene, SceneDraw) else (lambda: scene)
        return self._present(self.safety_state(0), lambda: self.layout.view_bounds(scenario()), list(self._trail),
                             self._tol)

    def close_extras(self, **kwargs: Any) -> None:
        """Close the window, if any (safe to call twice)."""
        self._close_window()

    @property
    def goal_tolerance(self) -> float:
        """Rear-axle distance to the goal that counts as arrival [m]."""
        return self._tol
