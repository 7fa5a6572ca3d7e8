"""Scenes: the paper's two scenarios and plain-data scene descriptions.

A :class:`Scenario` is plain data (start, goal, obstacles, optional arena); the environment and the
closed-loop simulator both build their world from it.

Paper scenarios (Section IV; obstacle sizes are not given in the paper, we chose them):

* ``static`` — start (0, 0, 0), goal (5, 4, 0), two static discs of radius 0.4 m at (1.47, 1.24) and
  (3.47, 2.84): 30 % and 70 % along the straight segment (0, 0)→(5, 4), 5 cm to its left, so the
  straight path is blocked and the robot must steer around them.
* ``dynamic`` — start (0, 0, 0), goal (5, 4.2, 0), two discs of radius 0.4 m moving from (3.5, 1.5)
  to (0.3, 1.5) and from (5.0, 3.0) to (0.3, 3.0) at 0.5 m/s, stopping at their end points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cbf_gym.obstacles import Obstacle, Segment, Static

__all__ = ["PAPER_OBSTACLE_RADIUS", "Scenario", "paper_dynamic", "paper_static"]

PAPER_OBSTACLE_RADIUS = 0.4  # [m] our choice; the paper does not state it


@dataclass(frozen=True)
class Scenario:
    """A scene: where the robot starts, where it must go and what is in the way.

    Attributes:
        name: Short identifier.
        start: Initial rear-axle pose (x [m], y [m], θ [rad]).
        goal: Goal pose of the rear axle (x [m], y [m], θ [rad]).
        obstacles: Circular obstacles with their motion models (templates; users copy them).
        arena: Optional walls (x_min, x_max, y_min, y_max) [m]; ``None`` for an open scene.
    """

    name: str
    start: NDArray[np.float64]
    goal: NDArray[np.float64]
    obstacles: tuple[Obstacle, ...] = field(default_factory=tuple)
    arena: tuple[float, float, float, float] | None = None


def _straight_path_point(fraction: float, lateral: float) -> tuple[float, float]:
    """Point ``fraction`` along (0, 0)→(5, 4), shifted ``lateral`` [m] to the left of it."""
    d = np.array([5.0, 4.0])
    n = np.array([-d[1], d[0]]) / np.hypot(*d)
    p = fraction * d + lateral * n
    return round(float(p[0]), 2), round(float(p[1]), 2)


def paper_static(radius: float = PAPER_OBSTACLE_RADIUS) -> Scenario:
    """The paper's static scenario (Fig. 1 and 2).

    Args:
        radius: Obstacle radius [m].

    Returns:
        The scenario.
    """
    obstacles = tuple(
        Obstacle(radius, Static(_straight_path_point(frac, 0.05))) for frac in (0.3, 0.7)
    )
    return Scenario("static", np.array([0.0, 0.0, 0.0]), np.array([5.0, 4.0, 0.0]), obstacles)


def paper_dynamic(radius: float = PAPER_OBSTACLE_RADIUS, speed: float = 0.5) -> Scenario:
    """The paper's dynamic scenario (Fig. 3 and 4).

    Args:
        radius: Obstacle radius [m].
        speed: Obstacle speed [m/s].

    Returns:
        The scenario.
    """
    obstacles = (
        Obstacle(radius, Segment((3.5, 1.5), (0.3, 1.5), speed)),
        Obstacle(radius, Segment((5.0, 3.0), (0.3, 3.0), speed)),
    )
    return Scenario("dynamic", np.array([0.0, 0.0, 0.0]), np.array([5.0, 4.2, 0.0]), obstacles)
