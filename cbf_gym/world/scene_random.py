"""Seeded random scenes in a walled rectangular arena, with named difficulty levels.

Every draw comes from the :class:`numpy.random.Generator` passed to :func:`random_scene` (the
environment hands down its ``np_random``), so a seed fixes the scene. The arena is centred on the
origin; its walls bound the robot and the obstacles alike.

Difficulty levels (:data:`LEVELS`; speeds are drawn uniformly in [max_speed/2, max_speed]):

=====  =========================  =========  ==========  ===========  =========  ==============
level  motion                     obstacles  radius [m]  speed [m/s]  arena [m]  goal tol. [m]
=====  =========================  =========  ==========  ===========  =========  ==============
0      static                     4          0.3–0.6     0            8 × 8      0.3
1      crossing (slow traffic)    5          0.25–0.5    0.2–0.4      8 × 8      0.3
2      bouncing (dense, faster)   8          0.25–0.5    0.5–1.0      8 × 8      0.3
=====  =========================  =========  ==========  ===========  =========  ==============

The random scenes' goal tolerance is part of the task (a target about the robot's size); the
paper's 0.1 m (``SimParams.goal_tolerance``, used by the fixed scenes) asks for a precise stop that
slows reinforcement learning down: PPO (SB3 defaults but ``n_steps=512``, 4 envs, one seed) with
the safety filter reached the level-1 goal in 93 % of 100 test episodes after 100k steps with
0.3 m, in 32 % with 0.1 m (hovering about 0.2 m away), with 0–2 % collisions.

Motion models: ``"static"``; ``"crossing"`` — ping-pong along a straight line across the arena that
crosses the start–goal segment between 25 % and 75 % of its length, starting at a random point and
direction; ``"bouncing"`` — constant speed in a random direction, reflected by the walls;
``"waypoints"`` — a closed loop through three random points.

Example:
    >>> import numpy as np
    >>> from cbf_gym.params import RobotParams
    >>> scene = random_scene(np.random.default_rng(0), LEVELS[1], RobotParams())
    >>> len(scene.obstacles), scene.arena
    (5, (-4.0, 4.0, -4.0, 4.0))
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.core.dynamics import robot_centre
from cbf_gym.params import RobotParams
from cbf_gym.world._scenario import Scenario
from cbf_gym.world.motion_batches import Batch, BouncingBatch, StaticBatch, WaypointsBatch
from cbf_gym.world.obstacles import Bouncing, MotionModel, Obstacle, Static, Waypoints

__all__ = ["LEVELS", "MOTIONS", "SceneConfig", "SceneDraw", "draw_kernel", "draw_scene", "random_scene", "scene_config"]

MOTIONS: tuple[str, ...] = ("static", "crossing", "bouncing", "waypoints")
_MIN_PATH = 1e-3  # [m] shorter crossing paths (an obstacle wedged in a corner) are redrawn


def _positive(value: Any, name: str, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"SceneConfig.{name} must be a number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"SceneConfig.{name} must be finite and {'>=' if allow_zero else '>'} 0, got {value!r}")
    return value


def _pair(value: Any, name: str) -> tuple[float, float]:
    try:
        a, b = value
    except (TypeError, ValueError) as exc:
        raise ValueError(f"SceneConfig.{name} must be a pair of numbers, got {value!r}") from exc
    return _positive(a, name), _positive(b, name)


@dataclass(frozen=True)
class SceneConfig:
    """How random scenes are drawn.

    Attributes:
        arena_size: Width and height of the arena, centred on the origin [m].
        n_obstacles: Number of obstacles.
        radius_range: Obstacle radii are uniform in [low, high] [m].
        max_speed: Obstacle speeds are uniform in [max_speed/2, max_speed] [m/s] (ignored when static).
        motion: One of :data:`MOTIONS`.
        start_clearance: Smallest gap between the robot disc at the start and any obstacle disc [m].
        goal_clearance: Smallest gap between the robot disc at the goal and any obstacle disc at t = 0 [m].
        wall_margin: Smallest gap between the robot disc (at the start and the goal) and the walls [m].
        min_goal_distance: Smallest start-to-goal distance of the rear axle [m].
        goal_tolerance: Rear-axle distance to the goal that counts as arrival [m].
        max_tries: Rejection-sampling attempts per draw before giving up.
    """

    arena_size: tuple[float, float] = (8.0, 8.0)
    n_obstacles: int = 5
    radius_range: tuple[float, float] = (0.25, 0.5)
    max_speed: float = 0.4
    motion: str = "crossing"
    start_clearance: float = 0.5
    goal_clearance: float = 0.3
    wall_margin: float = 0.5
    min_goal_distance: float = 4.0
    goal_tolerance: float = 0.3
    max_tries: int = 1000

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "arena_size", _pair(self.arena_size, "arena_size"))
        lo, hi = _pair(self.radius_range, "radius_range")
        if lo > hi:
            raise ValueError(f"SceneConfig.radius_range must have low <= high, got {self.radius_range!r}")
        put(self, "radius_range", (lo, hi))
        for name in ("n_obstacles", "max_tries"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f"SceneConfig.{name} must be a non-negative integer, got {value!r}")
            put(self, name, int(value))
        if self.max_tries < 1:
            raise ValueError("SceneConfig.max_tries must be >= 1")
        for name in ("max_speed", "start_clearance", "goal_clearance", "wall_margin", "min_goal_distance"):
            put(self, name, _positive(getattr(self, name), name, allow_zero=True))
        put(self, "goal_tolerance", _positive(self.goal_tolerance, "goal_tolerance"))
        if self.motion not in MOTIONS:
            raise ValueError(f"SceneConfig.motion must be one of {MOTIONS}, got {self.motion!r}")
        if self.motion != "static" and self.max_speed <= 0:
            raise ValueError(f"SceneConfig.max_speed must be > 0 for motion={self.motion!r}")
        if 2.0 * hi >= min(self.arena_size):
            raise ValueError(f"SceneConfig.radius_range {self.radius_range} too large for the arena "
                             f"{self.arena_size}")

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Arena (x_min, x_max, y_min, y_max) [m]."""
        w, h = self.arena_size
        return (-w / 2.0, w / 2.0, -h / 2.0, h / 2.0)

    @property
    def speed_bound(self) -> float:
        """Largest obstacle speed this config can draw [m/s]."""
        return 0.0 if self.motion == "static" else self.max_speed


LEVELS: dict[int, SceneConfig] = {
    0: SceneConfig(n_obstacles=4, radius_range=(0.3, 0.6), max_speed=0.0, motion="static"),
    1: SceneConfig(n_obstacles=5, radius_range=(0.25, 0.5), max_speed=0.4, motion="crossing"),
    2: SceneConfig(n_obstacles=8, radius_range=(0.25, 0.5), max_speed=1.0, motion="bouncing"),
}


def scene_config(level: int, **overrides: Any) -> SceneConfig:
    """The config of ``level`` with every override that is not ``None`` applied (and validated).

    Args:
        level: A key of :data:`LEVELS`.
        **overrides: :class:`SceneConfig` fields, e.g. ``n_obstacles=6``; ``None`` keeps the level's.

    Returns:
        The config.
    """
    if level not in LEVELS:
        raise ValueError(f"level must be one of {sorted(LEVELS)}, got {level!r}")
    names = {f.name for f in fields(SceneConfig)}
    unknown = set(overrides) - names
    if unknown:
        raise ValueError(f"unknown SceneConfig fields {sorted(unknown)}")
    return replace(LEVELS[level], **{k: v for k, v in overrides.items() if v is not None})


def _uniform(rng: np.random.Generator, low: float, high: float) -> float:
    """``rng.uniform(low, high)`` bit for bit, at a third of its cost.

    numpy's scalar ``uniform`` is ``low + (high − low)·U`` with U the generator's next ``random()`` double
    (one draw either way); a span that is negative or not finite goes to ``rng.uniform`` for its errors.
    """
    span = high - low
    if not 0.0 <= span < math.inf:
        return float(rng.uniform(low, high))
    return low + span * rng.random()


def _uniform_box(rng: np.random.Generator, bounds: tuple[float, float, float, float],
                 shrink: float) -> NDArray[np.float64]:
    x0, x1, y0, y1 = bounds
    return np.array([_uniform(rng, x0 + shrink, x1 - shrink), _uniform(rng, y0 + shrink, y1 - shrink)])


def _start_and_goal(rng: np.random.Generator, cfg: SceneConfig,
                    robot: RobotParams) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    # The disc centre lies within l of the rear axle, so this shrink keeps the disc wall_margin inside.
    shrink = robot.radius + robot.lookahead + cfg.wall_margin
    bounds = cfg.bounds
    if min(cfg.arena_size) <= 2.0 * shrink:
        raise ValueError(f"arena {cfg.arena_size} too small for the robot and wall_margin")
    x0, x1, y0, y1 = bounds[0] + shrink, bounds[1] - shrink, bounds[2] + shrink, bounds[3] - shrink
    for _ in range(cfg.max_tries):
        sx, sy = _uniform(rng, x0, x1), _uniform(rng, y0, y1)
        gx, gy = _uniform(rng, x0, x1), _uniform(rng, y0, y1)
        dx, dy = gx - sx, gy - sy
        if np.hypot(dx, dy) >= cfg.min_goal_distance:
            start = np.array([sx, sy, _uniform(rng, -math.pi, math.pi)])
            goal = np.array([gx, gy, math.atan2(dy, dx)])
            return start, goal
    raise ValueError(f"no start/goal pair {cfg.min_goal_distance} m apart fits in the arena {cfg.arena_size}")


# One obstacle's draw: its initial position [m] and the arguments of its model (built only once accepted):
# static (position,), crossing (a, b, speed, offset), bouncing (position, velocity, radius), waypoints (model,).
Draw = tuple[NDArray[np.float64], tuple[Any, ...]]


@dataclass(frozen=True)
class SceneDraw:
    """A random scene as drawn, before any motion model is built (:func:`random_scene` builds them).

    The native vector env reads these arrays directly instead of building and reading back model objects.

    Attributes:
        start: Initial rear-axle pose (x [m], y [m], θ [rad]).
        goal: Goal pose (x [m], y [m], θ [rad]).
        motion: The config's motion (one of :data:`MOTIONS`).
        arena: The config's bounds (x_min, x_max, y_min, y_max) [m].
        radii: Obstacle radii [m].
        args: Per obstacle, its model's arguments (see ``Draw``).
    """

    start: NDArray[np.float64]
    goal: NDArray[np.float64]
    motion: str
    arena: tuple[float, float, float, float]
    radii: tuple[float, ...]
    args: tuple[tuple[Any, ...], ...]

    def model(self, j: int) -> MotionModel:
        """Obstacle ``j``'s motion model (a new object)."""
        args = self.args[j]
        if self.motion == "crossing":
            a, b, speed, offset = args
            return Waypoints(np.array([a, b]), speed, loop=False, offset=offset)
        if self.motion == "static":
            return Static(args[0])
        if self.motion == "bouncing":
            position, velocity, radius = args
            return Bouncing(position, velocity, self.arena, radius)
        return args[0]  # type: ignore[no-any-return]  # waypoints: built while drawing

    def scenario(self) -> Scenario:
        """The scene, its motion models built (what :func:`random_scene` returns)."""
        obstacles = tuple(Obstacle(r, self.model(j)) for j, r in enumerate(self.radii))
        return Scenario("random", self.start, self.goal, obstacles, arena=self.arena)


def _crossing(rng: np.random.Generator, cfg: SceneConfig, start: NDArray[np.float64],
              goal: NDArray[np.float64], radius: float, speed: float) -> Draw | None:
    x0, x1, y0, y1 = cfg.bounds
    lo, hi = (x0 + radius, y0 + radius), (x1 - radius, y1 - radius)
    sx, sy, gx, gy = float(start[0]), float(start[1]), float(goal[0]), float(goal[1])
    f = _uniform(rng, 0.25, 0.75)
    cross = (min(max(sx + f * (gx - sx), lo[0]), hi[0]), min(max(sy + f * (gy - sy), lo[1]), hi[1]))
    phi = math.atan2(gy - sy, gx - sx) + math.pi / 2.0 + _uniform(rng, -math.pi / 4.0, math.pi / 4.0)
    u = (math.cos(phi), math.sin(phi))
    t_plus, t_minus = math.inf, -math.inf  # how far the line runs each way inside the shrunk arena
    for k in (0, 1):
        if u[k] != 0.0:
            t1, t2 = (lo[k] - cross[k]) / u[k], (hi[k] - cross[k]) / u[k]
            t_plus, t_minus = min(t_plus, max(t1, t2)), max(t_minus, min(t1, t2))
    length = t_plus - t_minus
    offset = _uniform(rng, 0.0, 2.0 * length)
    if length < _MIN_PATH:
        return None
    a = (cross[0] + t_minus * u[0], cross[1] + t_minus * u[1])
    b = (cross[0] + t_plus * u[0], cross[1] + t_plus * u[1])
    # Ping-pong: out along a→b for the first pass, back along b→a for the second.
    t0 = t_minus + offset if offset <= length else t_plus - (offset - length)
    return (cross[0] + t0 * u[0], cross[1] + t0 * u[1]), (a, b, speed, offset)  # type: ignore[return-value]


def _draw(rng: np.random.Generator, cfg: SceneConfig, start: NDArray[np.float64],
          goal: NDArray[np.float64], radius: float) -> Draw | None:
    """One obstacle's motion: its initial position and its model's arguments."""
    speed = _uniform(rng, cfg.max_speed / 2.0, cfg.max_speed) if cfg.motion != "static" else 0.0
    if cfg.motion == "crossing":
        return _crossing(rng, cfg, start, goal, radius, speed)
    if cfg.motion == "waypoints":
        pts = np.array([_uniform_box(rng, cfg.bounds, radius) for _ in range(3)])
        path = Waypoints(pts, speed, loop=True)
        model = Waypoints(pts, speed, loop=True, offset=_uniform(rng, 0.0, path.path_length))
        return model.initial_position, (model,)
    position = _uniform_box(rng, cfg.bounds, radius)
    if cfg.motion == "static":
        return position, (position,)
    phi = _uniform(rng, -math.pi, math.pi)
    return position, (position, (speed * math.cos(phi), speed * math.sin(phi)), radius)


def draw_scene(rng: np.random.Generator, config: SceneConfig, robot: RobotParams) -> SceneDraw:
    """The draws of :func:`random_scene` (the same generator calls in the same order), no model built.

    Args:
        rng: The only source of randomness.
        config: What to draw.
        robot: Robot geometry (for the clearances at the start and the goal).

    Returns:
        The draws; :meth:`SceneDraw.scenario` is ``random_scene(rng, config, robot)``.

    Raises:
        ValueError: When rejection sampling fails ``config.max_tries`` times (an overfull config).
    """
    start, goal = _start_and_goal(rng, config, robot)
    (sx, sy), (gx, gy) = robot_centre(start, robot.lookahead).tolist(), robot_centre(goal, robot.lookahead).tolist()
    r_robot, start_gap, goal_gap = robot.radius, config.start_clearance, config.goal_clearance
    radii: list[float] = []
    args: list[tuple[Any, ...]] = []
    lo, hi = config.radius_range
    hypot = math.hypot
    for i in range(config.n_obstacles):
        for _ in range(config.max_tries):
            radius = _uniform(rng, lo, hi)
            draw = _draw(rng, config, start, goal, radius)
            if draw is None:
                continue
            (zx, zy), arg = draw
            # _gap's arithmetic: hypot(centre − z) − robot radius − radius
            if (hypot(sx - zx, sy - zy) - r_robot - radius >= start_gap
                    and hypot(gx - zx, gy - zy) - r_robot - radius >= goal_gap):
                radii.append(radius)
                args.append(arg)
                break
        else:
            raise ValueError(f"could not place obstacle {i} clear of the start and goal; "
                             "reduce n_obstacles or radius_range")
    return SceneDraw(start, goal, config.motion, config.bounds, tuple(radii), tuple(args))


def draw_kernel(draws: Sequence[SceneDraw], total: int) -> Batch:
    """One motion kernel for the ``total`` obstacles of ``draws`` (all of one config), in their order.

    What ``make_batch`` of the models of ``[d.scenario() for d in draws]`` builds, argument for argument (the
    crossing's segment lengths as ``Waypoints`` computes them), without building the models.

    Args:
        draws: The scenes' draws.
        total: Their number of obstacles, > 0.

    Returns:
        The kernel, at indices 0 … total − 1.
    """
    motion, args = draws[0].motion, [a for d in draws for a in d.args]
    index = slice(0, total)
    if motion == "crossing":  # Waypoints((a, b), speed, loop=False, offset): a two-point ping-pong path
        a, b = np.array([arg[0] for arg in args]), np.array([arg[1] for arg in args])
        length = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])  # Waypoints' segment length, element-wise
        cums = [[0.0, L] for L in length.tolist()]
        return WaypointsBatch(np.stack([a, b], axis=1), cums, [float(arg[2]) for arg in args],
                              [float(arg[3]) for arg in args], "pingpong", index)
    if motion == "static":
        return StaticBatch(np.array([complex(p[0], p[1]) for p, in args], dtype=np.complex128), index)
    if motion == "bouncing":  # Bouncing(position, velocity, arena, radius): the box is the arena shrunk by radius
        x0, x1, y0, y1 = draws[0].arena
        r = np.array([arg[2] for arg in args], dtype=np.float64)[:, None]
        z0 = np.array([complex(p[0], p[1]) for p, _, _ in args], dtype=np.complex128)
        v0 = np.array([complex(v[0], v[1]) for _, v, _ in args], dtype=np.complex128)
        return BouncingBatch(z0, v0, np.array([[x0, y0]]) + r, np.array([[x1, y1]]) - r, index)
    models = [arg[0] for arg in args]  # waypoint loops: built while drawing
    return models[0].make_batch(models, index)  # type: ignore[no-any-return]


def random_scene(rng: np.random.Generator, config: SceneConfig, robot: RobotParams) -> Scenario:
    """Draw a scene: start and goal in the arena, then obstacles clear of both.

    Args:
        rng: The only source of randomness (pass the environment's ``np_random``).
        config: What to draw.
        robot: Robot geometry (for the clearances at the start and the goal).

    Returns:
        The scenario, with ``arena`` set to the config's bounds.

    Raises:
        ValueError: When rejection sampling fails ``config.max_tries`` times (an overfull config).
    """
    return draw_scene(rng, config, robot).scenario()
