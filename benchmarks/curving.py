"""A user-defined motion the layer's predictor cannot reproduce: obstacles circling a point (for the stress test).

:class:`Circling` is written as a user would write one (a :class:`~cbf_gym.world.obstacles.MotionModel` subclass
with ``_reset`` and ``step``): uniform motion on a circle, sampled at the control rate — over each step it holds the
chord velocity to the next point, so the time-varying CBF's ∂h/∂t is exact within the step while the horizon layer's
constant-velocity prediction (a NaN speed hint: no rule covers this model) is wrong over T. It promises
``max_speed``. :func:`circling_scene` turns a level-2 random scene into the same scene with every obstacle circling.
"""

from __future__ import annotations

import cmath
import math

import gymnasium as gym
import numpy as np

import cbf_gym
from cbf_gym.world.obstacles import MotionModel, Obstacle

__all__ = ["Circling", "circling_scene"]


class Circling(MotionModel):
    """Uniform circular motion about ``centre`` at ``rate`` [rad/s], from angle ``phase`` [rad] on radius ``rho`` [m].

    Args:
        centre: Centre of the circle (x, y) [m].
        rho: Its radius [m].
        rate: Angular rate [rad/s] (sign: the direction).
        phase: Starting angle [rad].
        dt: The control period the held velocities are planned for [s].
    """

    def __init__(self, centre: tuple[float, float], rho: float, rate: float, phase: float, dt: float = 0.1) -> None:
        self.centre, self.rho, self.rate, self.phase, self.dt = complex(*centre), rho, rate, phase, dt
        z = self.centre + rho * cmath.exp(1j * phase)
        super().__init__((z.real, z.imag))
        self._reset()

    @property
    def max_speed(self) -> float:
        """The chord speed never exceeds the speed on the circle [m/s]."""
        return abs(self.rho * self.rate)

    def _point(self, angle: float) -> complex:
        return self.centre + self.rho * cmath.exp(1j * angle)

    def _reset(self) -> None:
        self.angle = self.phase
        v = (self._point(self.angle + self.rate * self.dt) - self._point(self.angle)) / self.dt
        self._v = np.array([v.real, v.imag])

    def step(self, dt: float) -> None:
        """Move along the held chord velocity for ``dt``, then plan the next chord."""
        self._p = self._p + self._v * dt
        self.angle += self.rate * dt
        v = (self._point(self.angle + self.rate * self.dt) - self._point(self.angle)) / self.dt
        self._v = np.array([v.real, v.imag])


def circling_scene(seed: int, speed: tuple[float, float] = (0.5, 0.95)) -> cbf_gym.Scenario:
    """Level 2's random scene of ``seed`` with every obstacle circling through its drawn start [m/s range].

    The circle's radius (0.5–1.5 m), direction and speed (below 1 m/s) come from a generator seeded with ``seed``.
    """
    env = gym.make("cbf_gym/UnicycleNav-v0", level=2)
    env.reset(seed=seed)
    scene = env.unwrapped._world.scene
    rng = np.random.default_rng(10_000 + seed)
    obstacles = []
    for o in scene.obstacles:
        p = o.motion.initial_position
        rho = float(rng.uniform(0.5, 1.5))
        phase = float(rng.uniform(-math.pi, math.pi))
        rate = float(rng.uniform(*speed)) / rho * (1.0 if rng.random() < 0.5 else -1.0)
        centre = (p[0] - rho * math.cos(phase), p[1] - rho * math.sin(phase))
        obstacles.append(Obstacle(o.radius, Circling(centre, rho, rate, phase)))
    env.close()
    return cbf_gym.Scenario(name=f"circling-{seed}", start=scene.start, goal=scene.goal, obstacles=tuple(obstacles),
                            arena=scene.arena)
