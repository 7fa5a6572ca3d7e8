"""Each world's next random scene, drawn and loaded ahead in bulk, for the native vector env's resets.

World i's scenes come from its own generator only, one draw per episode, so when the next one is drawn
changes none of them: :class:`StagedScenes` keeps, per world, the initial state of its *next* episode
(the scene's draws, pose, goal, obstacle rows and motion hints). A reset copies a world's staged row into
the env's arrays (one fancy assignment per field) and marks it stale; stale rows are drawn again together,
all of them at once, when a reset needs one or when an eighth of the worlds are stale, so the fixed cost of
loading rows (building one motion kernel, writing every field) is shared by many worlds instead of paid at
every step that resets one. A fixed scene is staged once, in every row, and never turns stale.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.predict import motion_hints
from cbf_gym.core.dynamics import wrap_angle
from cbf_gym.envs.scene_source import SceneProvider
from cbf_gym.envs.vector_hints import MotionHintRows, draw_hints
from cbf_gym.world._scenario import Scenario
from cbf_gym.world.batched_motion import BatchedMotion
from cbf_gym.world.obstacle_set import ObstacleSet
from cbf_gym.world.scene_random import SceneDraw, draw_scene

__all__ = ["StagedScenes"]


class StagedScenes:
    """Per world, the next episode's start: its scene, pose, goal, obstacle rows and hints.

    Args:
        n: Worlds N.
        m: Obstacle rows M to start with.
        dt: Control period [s].
        source: Where the scenes come from (a random-scene config or a fixed scene).

    Attributes:
        motion: Obstacle rows of the next episodes (t = 0, first step planned).
        hints: Their motion hints.
        pose: Start poses (x [m], y [m], θ [rad], θ wrapped), (N, 3).
        goal: Goal poses, (N, 3).
        ready: Which rows hold a scene not yet taken.
    """

    def __init__(self, n: int, m: int, dt: float, source: SceneProvider) -> None:
        self.config, self.robot, self.fixed = source.config, source.robot, source.fixed
        self.motion = BatchedMotion(n, m, dt)
        self.hints = MotionHintRows(n, m)
        self.pose = np.zeros((n, 3))
        self.goal = np.zeros((n, 3))
        self.draws: list[SceneDraw | Scenario | None] = [None] * n
        self.ready = np.zeros(n, dtype=bool)
        self._threshold = max(1, n // 8)

    def invalidate(self, rows: NDArray[np.intp]) -> None:
        """Forget the staged scenes of ``rows`` (their generators were replaced; a fixed scene stays)."""
        if self.fixed is None:
            self.ready[rows] = False

    def take(self, rngs: Sequence[np.random.Generator], rows: NDArray[np.intp]) -> list[SceneDraw | Scenario]:
        """The next scenes of ``rows`` (drawing every stale row first if one of them is stale); they turn stale.

        Args:
            rngs: Each world's generator (a stale row draws from its own, the next scene of its sequence).
            rows: The worlds that start an episode.

        Returns:
            Their scenes (the staged arrays hold their state until the next refill).
        """
        if self.fixed is not None:
            if not self.ready.all():
                self._stage_fixed(self.fixed)
            return [self.fixed] * rows.size
        if not self.ready[rows].all() or np.count_nonzero(~self.ready) >= self._threshold:
            self._refill(rngs, np.flatnonzero(~self.ready))
        self.ready[rows] = False
        return [self.draws[i] for i in rows.tolist()]  # type: ignore[misc]

    def _stage_fixed(self, fixed: Scenario) -> None:
        """The fixed scene in every row: its reset state loaded once (one world), then copied."""
        n, rows = len(self.draws), np.arange(len(self.draws))
        one = BatchedMotion(1, self.motion.m, self.motion.dt)
        obstacles = ObstacleSet(fixed.obstacles, dt=self.motion.dt)
        if obstacles.has_user_models:  # moved by each world's own set (the env's Python path)
            one.load_external(0, obstacles)
        else:
            one.load(0, obstacles)
        self.motion.copy_rows(rows, one, 0)
        hints = tuple(np.concatenate([h] * n) for h in motion_hints(fixed.obstacles))
        self.hints.set_rows(rows, [len(fixed.obstacles)] * n, hints, self.motion.m)  # type: ignore[arg-type]
        x, y, th = (float(a) for a in fixed.start)
        self.pose[:] = (x, y, wrap_angle(th))
        self.goal[:] = fixed.goal
        self.draws = [fixed] * n
        self.ready[:] = True

    def _refill(self, rngs: Sequence[np.random.Generator], rows: NDArray[np.intp]) -> None:
        config, robot = self.config, self.robot
        listed = rows.tolist()
        draws = [draw_scene(rngs[i], config, robot) for i in listed]
        for i, draw in zip(listed, draws, strict=True):
            self.draws[i] = draw
            x, y, th = draw.start.tolist()
            self.pose[i] = (x, y, wrap_angle(th))
            self.goal[i] = draw.goal
        self.motion.load_draws(rows, draws)
        self.hints.set_rows(rows, [len(d.radii) for d in draws], draw_hints(draws), self.motion.m)
        self.ready[rows] = True
