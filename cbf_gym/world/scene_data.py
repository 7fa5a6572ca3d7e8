"""Custom scenes from plain data (what YAML or JSON gives), validated strictly.

A scene is a mapping with ``start`` and ``goal`` poses ``(x [m], y [m], θ [rad])``, an optional list
of ``obstacles``, an optional ``arena`` ``(x_min, x_max, y_min, y_max)`` [m] (walls; the scene is open
without it) and an optional ``name``. Each obstacle is one of:

* ``{"position": (x, y), "radius": r}`` — static;
* ``{"position": …, "radius": …, "velocity": (vx, vy)}`` — constant velocity; add ``"bounce": true``
  to reflect it off the arena walls (needs ``arena``);
* ``{"waypoints": [(x, y), …], "speed": s, "radius": r, "loop": bool}`` — along a polyline, looping
  or (``loop`` false, the default) ping-ponging; optional ``"stop_at_end": true`` and
  ``"offset": metres already travelled at t = 0``.

Anything else is rejected with a :class:`ValueError` that names the offending entry: an unknown key,
a NaN or infinite coordinate, a non-positive radius, a start where the robot disc already overlaps
an obstacle (or a wall), a goal inside a static obstacle or outside the arena.

Example:
    >>> scene = scene_from_dict({"start": (0, 0, 0), "goal": (5, 4, 0),
    ...                          "obstacles": [{"position": (2, 2), "radius": 0.4}]})
    >>> scene.name, len(scene.obstacles)
    ('custom', 1)
    >>> scene_from_dict({"start": (0, 0, 0), "goal": (5, 4, 0), "obstacles": [{"position": (0, 0),
    ...                  "radius": 0.4}]})
    Traceback (most recent call last):
    ...
    ValueError: obstacles[0]: the robot disc at the start overlaps this obstacle (clearance -0.500 m)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.core.certificates import Walls
from cbf_gym.core.dynamics import robot_centre
from cbf_gym.core.inputs import as_vector
from cbf_gym.params import RobotParams
from cbf_gym.world._scenario import Scenario
from cbf_gym.world.obstacles import Bouncing, ConstantVelocity, MotionModel, Obstacle, Static, Waypoints

__all__ = ["SCENE_KEYS", "scene_from_dict", "validate_scene"]

SCENE_KEYS: frozenset[str] = frozenset({"name", "start", "goal", "obstacles", "arena"})
_POINT_KEYS = frozenset({"position", "radius", "velocity", "bounce"})
_PATH_KEYS = frozenset({"waypoints", "speed", "radius", "loop", "stop_at_end", "offset"})


def _vector(value: Any, size: int, name: str) -> NDArray[np.float64]:
    try:
        return as_vector(value, size, name)
    except TypeError as exc:
        raise ValueError(str(exc)) from exc


def _pose(value: Any, name: str) -> NDArray[np.float64]:
    try:
        return _vector(value, 3, name)
    except ValueError as exc:
        raise ValueError(f"{exc}; a pose is (x [m], y [m], θ [rad]), e.g. {name}=(0.0, 0.0, 0.0)") from exc


def _number(value: Any, name: str, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if value < 0 or (positive and value == 0):
        raise ValueError(f"{name} must be {'>' if positive else '>='} 0, got {value!r}")
    return value


def _flag(spec: Mapping[str, Any], key: str, name: str) -> bool:
    value = spec.get(key, False)
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}.{key} must be true or false, got {value!r}")
    return bool(value)


def _arena(value: Any) -> tuple[float, float, float, float] | None:
    if value is None:
        return None
    a = _vector(value, 4, "arena")
    Walls.box(*a)  # raises ValueError unless x_min < x_max and y_min < y_max
    return (float(a[0]), float(a[1]), float(a[2]), float(a[3]))


def _motion(spec: Mapping[str, Any], name: str, radius: float,
            arena: tuple[float, float, float, float] | None) -> MotionModel:
    if "waypoints" in spec:
        unknown = set(spec) - _PATH_KEYS
        if unknown:
            raise ValueError(f"{name}: unknown or conflicting keys {sorted(unknown)} for a waypoint obstacle "
                             f"(allowed: {sorted(_PATH_KEYS)})")
        if "speed" not in spec:
            raise ValueError(f"{name}: a waypoint obstacle needs 'speed'")
        pts = spec["waypoints"]
        if not isinstance(pts, Sequence) or isinstance(pts, str) or len(pts) < 2:
            raise ValueError(f"{name}.waypoints must be a list of at least two (x, y) points")
        points = np.array([_vector(p, 2, f"{name}.waypoints[{k}]") for k, p in enumerate(pts)])
        if np.any(np.all(np.diff(points, axis=0) == 0, axis=1)):
            raise ValueError(f"{name}.waypoints: consecutive points must differ")
        return Waypoints(points, _number(spec["speed"], f"{name}.speed"), loop=_flag(spec, "loop", name),
                         stop_at_end=_flag(spec, "stop_at_end", name),
                         offset=_number(spec.get("offset", 0.0), f"{name}.offset", positive=False))
    unknown = set(spec) - _POINT_KEYS
    if unknown:
        raise ValueError(f"{name}: unknown keys {sorted(unknown)} (allowed: {sorted(_POINT_KEYS)} or "
                         f"{sorted(_PATH_KEYS)})")
    if "position" not in spec:
        raise ValueError(f"{name}: an obstacle needs 'position' or 'waypoints'")
    position = _vector(spec["position"], 2, f"{name}.position")
    bounce = _flag(spec, "bounce", name)
    if "velocity" not in spec:
        if bounce:
            raise ValueError(f"{name}: 'bounce' needs a 'velocity'")
        return Static(position)
    velocity = _vector(spec["velocity"], 2, f"{name}.velocity")
    if not bounce:
        return ConstantVelocity(position, velocity)
    if arena is None:
        raise ValueError(f"{name}: 'bounce' needs the scene's 'arena'")
    try:
        return Bouncing(position, velocity, arena, radius)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from exc


def _obstacle(spec: Any, index: int, arena: tuple[float, float, float, float] | None) -> Obstacle:
    name = f"obstacles[{index}]"
    if not isinstance(spec, Mapping):
        raise ValueError(f"{name} must be a mapping, got {type(spec).__name__}")
    bad = [k for k in spec if not isinstance(k, str)]
    if bad:
        raise ValueError(f"{name}: keys must be strings, got {bad!r}")
    if "radius" not in spec:
        raise ValueError(f"{name}: missing 'radius'")
    radius = _number(spec["radius"], f"{name}.radius")
    return Obstacle(radius, _motion(spec, name, radius, arena))


def _wall_clearance(pose: NDArray[np.float64], robot: RobotParams,
                    arena: tuple[float, float, float, float]) -> float:
    c = robot_centre(pose, robot.lookahead)
    x0, x1, y0, y1 = arena
    return min(c[0] - x0, x1 - c[0], c[1] - y0, y1 - c[1]) - robot.radius


def validate_scene(scene: Scenario, robot: RobotParams) -> None:
    """Check a scene's geometry for ``robot``, raising on the first problem.

    The robot disc at the start must be clear of every obstacle (at t = 0) and inside the walls; the
    robot disc at the goal must be outside every static obstacle and inside the walls.

    Args:
        scene: The scene (from data, a constructor or a generator).
        robot: Robot geometry.

    Raises:
        ValueError: Naming the offending obstacle, start or goal.
    """
    start = _pose(scene.start, "start")
    goal = _pose(scene.goal, "goal")
    arena = _arena(scene.arena)
    obstacles = list(scene.obstacles)
    c_start = robot_centre(start, robot.lookahead)
    c_goal = robot_centre(goal, robot.lookahead)
    for i, o in enumerate(obstacles):
        z0 = o.motion.initial_position
        gap = float(np.hypot(*(c_start - z0))) - robot.radius - o.radius
        if gap < 0:
            raise ValueError(f"obstacles[{i}]: the robot disc at the start overlaps this obstacle "
                             f"(clearance {gap:.3f} m)")
        if isinstance(o.motion, Static) and float(np.hypot(*(c_goal - z0))) < robot.radius + o.radius:
            raise ValueError(f"obstacles[{i}]: the goal lies inside this static obstacle (for the robot disc)")
    if arena is not None:
        for label, pose in (("start", start), ("goal", goal)):
            gap = _wall_clearance(pose, robot, arena)
            if gap < 0:
                raise ValueError(f"{label}: the robot disc is outside the arena walls (clearance {gap:.3f} m)")


def scene_from_dict(data: Mapping[str, Any], robot: RobotParams | None = None) -> Scenario:
    """Build and validate a :class:`~cbf_gym.world.scenarios.Scenario` from plain data.

    Args:
        data: ``{"start": …, "goal": …, "obstacles": [...], "arena": …, "name": …}`` (see the module
            docstring).
        robot: Robot geometry for the start/goal checks (default: the paper's).

    Returns:
        The scenario.

    Raises:
        ValueError: Naming the first invalid entry.
    """
    robot = robot if robot is not None else RobotParams()
    if not isinstance(data, Mapping):
        raise ValueError(f"a scene must be a mapping, got {type(data).__name__}")
    unknown = set(data) - SCENE_KEYS
    if unknown:
        raise ValueError(f"scene: unknown keys {sorted(map(str, unknown))} (allowed: {sorted(SCENE_KEYS)})")
    missing = [key for key in ("start", "goal") if data.get(key) is None]
    if missing:
        got = sorted(str(k) for k, v in data.items() if v is not None)
        fix = " and ".join(f'"{k}": [x, y, θ]' for k in missing)
        raise ValueError(f"a scene needs 'start' and 'goal': got {got or 'nothing'}, missing "
                         f"{' and '.join(repr(k) for k in missing)}; add {fix} [m, m, rad]")
    start = _pose(data["start"], "start")
    goal = _pose(data["goal"], "goal")
    arena = _arena(data.get("arena"))
    specs = data.get("obstacles") or []
    if isinstance(specs, Mapping):
        raise ValueError("obstacles must be a list of mappings, got one mapping: wrap it in a list, "
                         "obstacles=[{'position': (x, y), 'radius': r}]")
    if not isinstance(specs, Sequence) or isinstance(specs, (str, bytes)):
        raise ValueError(f"obstacles must be a list of mappings such as {{'position': (x, y), 'radius': r}}, "
                         f"got {type(specs).__name__}")
    obstacles = [_obstacle(spec, i, arena) for i, spec in enumerate(specs)]
    name = data.get("name", "custom")
    if not isinstance(name, str):
        raise ValueError(f"name must be a string, got {name!r}")
    scene = Scenario(name, start, goal, tuple(obstacles), arena=arena)
    validate_scene(scene, robot)
    return scene
