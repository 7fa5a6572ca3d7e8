"""Residual policy learning on top of a nominal controller: the learner proposes a correction, not the action.

The learner's action ``a ∈ [-1, 1]²`` is added to the nominal controller's normalised action ``b(s)`` and the sum
``clip(b(s) + scale·a, -1, 1)`` goes on to the env (through the safety filter when there is one, which then
judges the *sum*: its interventions and corrections are those of the combined policy). The observation grows by
the two entries of ``b(s)`` the next step will add, so the learner sees what it is correcting. Residual RL
(Silver, Allen, Tenenbaum & Kaelbling, arXiv 1812.06298; Johannink et al., ICRA 2019) starts the learner from the
nominal controller's behaviour (a = 0 is the controller itself) instead of from a random policy.

The nominal controller is :class:`agents.policies.NavigationPolicy` (``"clf"``) or the paper's
:class:`agents.policies.CLFPolicy` (``"clf-paper"``); both read ``env.unwrapped.safety_state()``. It is called once
per step, for the state the observation describes, and keeps its own episode state (reset with the env).
NavigationPolicy's deadlock escape reads "the filter changed my proposal" from ``previous_action``; under a residual
it also sees the learner's change there, so it may escape earlier than it would alone.

Example:
    >>> import gymnasium as gym
    >>> import cbf_gym
    >>> env = ResidualAction(cbf_gym.SafetyFilter(gym.make("cbf_gym/PaperStatic-v0")), base="clf", scale=0.5)
    >>> obs, _ = env.reset(seed=0)
    >>> obs.shape, env.action_space.shape
    ((37,), (2,))
"""

from __future__ import annotations

import math
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from agents.policies import CLFPolicy, NavigationPolicy

__all__ = ["BASES", "DEFAULT_SCALE", "ResidualAction", "residual_kwargs"]

BASES = ("clf", "clf-paper")
DEFAULT_SCALE = 0.5  # [normalised action units] largest residual per component, the one default of every CLI


class ResidualAction(gym.Wrapper[NDArray[np.float32], NDArray[np.float32], Any, Any],
                     gym.utils.RecordConstructorArgs):
    """Execute ``clip(b(s) + scale·a, -1, 1)`` for the learner's ``a``; observe ``b(s)`` too.

    Args:
        env: A single cbf_gym env (possibly filtered) with a ``Box(-1, 1, (2,))`` action space and a flat ``Box``
            observation space.
        base: The nominal controller: ``"clf"`` (NavigationPolicy) or ``"clf-paper"`` (CLFPolicy).
        scale: Largest residual per action component, in normalised action units, > 0 (1: the learner can
            reverse the controller's action; default 0.5).

    Raises:
        ValueError: For an unknown ``base`` or a ``scale`` that is not a finite number > 0.
        TypeError: For a non-flat observation space.

    Per-step ``info`` adds ``residual_base`` (b(s), normalised) and ``residual_action`` (the executed sum before
    any filter, normalised).
    """

    def __init__(self, env: gym.Env[Any, Any], base: str = "clf", scale: float = DEFAULT_SCALE) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, base=base, scale=scale)
        gym.Wrapper.__init__(self, env)
        if base not in BASES:
            raise ValueError(f"base must be one of {BASES}, got {base!r}")
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale) or scale <= 0:
            raise ValueError(f"scale must be a finite number > 0, got {scale!r}")
        space = env.observation_space
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise TypeError(f"ResidualAction needs a flat Box observation space, got {space}")
        self.base, self.scale = base, float(scale)
        self.controller = NavigationPolicy(env) if base == "clf" else CLFPolicy(env)
        self.observation_space = gym.spaces.Box(np.concatenate([space.low, -np.ones(2, np.float32)]),
                                                np.concatenate([space.high, np.ones(2, np.float32)]),
                                                dtype=np.float32)
        self._b = np.zeros(2, dtype=np.float32)

    def _observe(self, obs: Any) -> NDArray[np.float32]:
        self._b = np.asarray(self.controller.predict(obs)[0], dtype=np.float32)
        return np.concatenate([np.asarray(obs, dtype=np.float32), self._b])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset the env and the controller; the observation ends with the controller's first action."""
        obs, info = self.env.reset(seed=seed, options=options)
        if hasattr(self.controller, "reset"):  # NavigationPolicy keeps episode state; CLFPolicy is memoryless
            self.controller.reset()
        return self._observe(obs), info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Add the residual to the controller's action and step.

        Raises:
            ValueError: For a NaN/inf or wrongly shaped action (nothing is stepped).
        """
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be 2 finite numbers, got {action!r}")
        b = self._b.copy()
        executed = np.clip(b + self.scale * np.clip(a, -1.0, 1.0), -1.0, 1.0).astype(np.float32)
        obs, reward, terminated, truncated, info = self.env.step(executed)
        info["residual_base"], info["residual_action"] = b, executed
        return self._observe(obs), reward, terminated, truncated, info


def residual_kwargs(kw: dict[str, Any]) -> dict[str, Any] | None:
    """The :class:`ResidualAction` kwargs of a run's ``train()`` arguments or ``config.yaml`` (``None``: none)."""
    if not kw.get("residual"):
        return None
    return {"base": kw["residual"], "scale": float(kw.get("residual_scale") or DEFAULT_SCALE)}
