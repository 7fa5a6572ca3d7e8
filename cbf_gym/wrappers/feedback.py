"""Training signals that tell a learner what the safety filter did: a correction penalty and filter observations.

A policy trained through :class:`~cbf_gym.wrappers.safety_filter.SafetyFilter` keeps its own *proposal*;
nothing in the plain reward or observation says that the filter changed it. This module adds, on top of a
filter (reading only its flat per-step ``filter_*`` info):

* a **correction penalty**, r − k·‖u_exec − u_prop‖ with the norm in physical units (v [m/s], ω [rad/s]),
  exactly ``info["filter_correction"]`` — graded, unlike the filter's indicator ``intervention_penalty``;
* **filter observations**: the observation grows by :data:`FEEDBACK_SIZE` entries describing the previous
  step's filtering — the correction (executed − proposed) in normalised action units, the intervened flag, and
  the smallest barrier value squashed to (−1, 1) by ``tanh(h_min / h_scale)``.

The functions are pure and reusable (a vector filter can call them on its arrays); :class:`FilterFeedback` is
the single-env wrapper that applies them.

Example:
    >>> import gymnasium as gym
    >>> import cbf_gym
    >>> from cbf_gym.wrappers.feedback import FilterFeedback
    >>> env = FilterFeedback(cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0")), correction_penalty=0.1,
    ...                      observe_filter=True)
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, obs[-4:].tolist()
    ((39,), [0.0, 0.0, 0.0, 1.0])
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "FEEDBACK_SIZE",
    "CorrectionPenaltySetter",
    "FilterFeedback",
    "InterventionPenaltySetter",
    "VectorFilterFeedback",
    "corrected_reward",
    "feedback_array",
    "feedback_bounds",
    "feedback_features",
    "feedback_space",
    "initial_features",
    "nonnegative",
]

FEEDBACK_SIZE = 4  # correction (v, ω) normalised, intervened flag, scaled smallest barrier value
_LOW = np.array([-2.0, -2.0, 0.0, -1.0], dtype=np.float32)
_HIGH = np.array([2.0, 2.0, 1.0, 1.0], dtype=np.float32)


def nonnegative(value: float, name: str) -> float:
    """``value`` as a float, or ``TypeError``/``ValueError`` naming ``name`` unless it is a finite number >= 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {type(value).__name__}")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return float(value)


class CorrectionPenaltySetter:
    """``set_correction_penalty(k)`` for a wrapper holding ``correction_penalty`` (what a schedule calls)."""

    correction_penalty: float

    def set_correction_penalty(self, correction_penalty: float) -> None:
        """Change k of the correction penalty from the next step on (a schedule, e.g. a warm-up ramp).

        Raises:
            TypeError: If ``correction_penalty`` is not a number.
            ValueError: If it is negative or not finite (``k`` is left unchanged).
        """
        self.correction_penalty = nonnegative(correction_penalty, "correction_penalty")


class InterventionPenaltySetter:
    """``set_intervention_penalty(p)`` for a filter holding ``intervention_penalty`` (what a schedule calls)."""

    intervention_penalty: float

    def set_intervention_penalty(self, intervention_penalty: float) -> None:
        """Change the indicator penalty from the next step on (a schedule).

        Raises:
            TypeError: If ``intervention_penalty`` is not a number.
            ValueError: If it is negative or not finite (the penalty is left unchanged).
        """
        self.intervention_penalty = nonnegative(intervention_penalty, "intervention_penalty")


def corrected_reward(reward: SupportsFloat, correction: float, k: float) -> float:
    """The reward minus the correction penalty, r − k·‖u_exec − u_prop‖.

    Args:
        reward: The env's (or filter's) reward.
        correction: ``info["filter_correction"]``, ‖executed − proposed‖ in physical units (v [m/s], ω [rad/s]).
        k: Penalty weight [reward per unit of correction], >= 0.

    Returns:
        The penalised reward as a Python float.

    Example:
        >>> corrected_reward(1.0, 0.5, 0.2)
        0.9
    """
    return float(reward) - k * float(correction)


def feedback_bounds() -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """(low, high) of the :data:`FEEDBACK_SIZE` feedback entries.

    The correction's components lie in [−2, 2] (both actions in [−1, 1]), the flag in {0, 1} and the squashed
    barrier value in [−1, 1].
    """
    return _LOW.copy(), _HIGH.copy()


def feedback_space(space: gym.spaces.Box) -> gym.spaces.Box:
    """``space`` (a flat float ``Box``) grown by the feedback entries at its end.

    Raises:
        TypeError: If ``space`` is not a one-dimensional ``Box``.
    """
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise TypeError(f"filter observations need a flat Box observation space, got {space}")
    low, high = feedback_bounds()
    return gym.spaces.Box(np.concatenate([space.low.astype(np.float32), low]),
                          np.concatenate([space.high.astype(np.float32), high]), dtype=np.float32)


def initial_features() -> NDArray[np.float32]:
    """The feedback of a step that had no filtering before it (an episode's first observation, or no filter).

    No correction, not intervened, and the barrier entry at its "far from everything" end, 1.0 (``h = +inf``).
    """
    return np.array([0.0, 0.0, 0.0, 1.0], dtype=np.float32)


def feedback_array(
    proposed: NDArray[np.float64],
    executed: NDArray[np.float64],
    intervened: NDArray[np.bool_],
    min_h: NDArray[np.float64],
    u_max: NDArray[np.float64],
    h_scale: float = 1.0,
) -> NDArray[np.float32]:
    """The feedback entries of N filtered steps at once (for a vector filter: no loop over envs).

    Args:
        proposed: Proposals, physical (v [m/s], ω [rad/s]), shape (N, 2).
        executed: Executed actions, physical, shape (N, 2).
        intervened: The filter's intervened flags, shape (N,).
        min_h: Smallest barrier values [m² obstacles, m walls], shape (N,); ``inf`` with no barrier, NaN unknown.
        u_max: (v_max [m/s], ω_max [rad/s]).
        h_scale: Barrier value that maps to tanh(1) ≈ 0.76, > 0.

    Returns:
        Shape (N, :data:`FEEDBACK_SIZE`), float32: ``[(v_exec − v_prop)/v_max, (ω_exec − ω_prop)/ω_max,
        intervened, tanh(h_min / h_scale)]``; a NaN ``h_min`` is reported as −1 (nothing known to be safe).
    """
    corr = np.clip((np.asarray(executed, np.float64) - np.asarray(proposed, np.float64)) / u_max, -2.0, 2.0)
    h = np.asarray(min_h, dtype=np.float64)
    scaled = np.where(np.isnan(h), -1.0, np.tanh(np.nan_to_num(h, nan=0.0) / h_scale))
    out = np.empty((corr.shape[0], FEEDBACK_SIZE), dtype=np.float32)
    out[:, :2] = corr
    out[:, 2] = np.asarray(intervened, dtype=bool)
    out[:, 3] = scaled
    return out


def feedback_features(info: Mapping[str, Any], u_max: NDArray[np.float64], h_scale: float = 1.0) -> NDArray[np.float32]:
    """What the filter did on one step, as the :data:`FEEDBACK_SIZE` observation entries (see :func:`feedback_array`).

    Args:
        info: A step's info with the filter's ``filter_proposed``, ``filter_executed`` (physical, shape (2,)),
            ``filter_intervened`` and ``filter_min_h`` keys.
        u_max: (v_max [m/s], ω_max [rad/s]), the action scale.
        h_scale: Barrier value that maps to tanh(1) ≈ 0.76 [m² for obstacle rows, m for walls], > 0.

    Returns:
        Shape (:data:`FEEDBACK_SIZE`,), float32.

    Raises:
        KeyError: If ``info`` lacks a filter key (the env is not filtered).
    """
    return feedback_array(np.asarray(info["filter_proposed"], np.float64)[None],
                          np.asarray(info["filter_executed"], np.float64)[None],
                          np.array([bool(info["filter_intervened"])]), np.array([float(info["filter_min_h"])]),
                          u_max, h_scale)[0]


def _find_filter(env: gym.Env[Any, Any]) -> Any:
    """The safety filter under ``env`` or ``None``.

    Recognised by its interface (``filter`` and ``episode_statistics``), not by class, so that
    :mod:`cbf_gym.wrappers.safety_filter` can import this module without an import cycle.
    """
    while isinstance(env, gym.Wrapper):
        if callable(getattr(env, "filter", None)) and callable(getattr(env, "episode_statistics", None)):
            return env
        env = env.env
    return None


class FilterFeedback(CorrectionPenaltySetter, gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """Penalise the filter's correction and/or append what it did to the observation.

    Sits on top of a :class:`~cbf_gym.wrappers.safety_filter.SafetyFilter` (directly or with wrappers between
    that keep its ``filter_*`` info). Without a filter underneath (``require_filter=False``, e.g. evaluating a
    filter-observing policy without the filter) the penalty is 0 and the observation's feedback entries stay at
    :func:`initial_features`, what the policy saw on every unfiltered step.

    Args:
        env: The filtered env; a flat ``Box`` observation space if ``observe_filter``.
        correction_penalty: k in r − k·‖u_exec − u_prop‖ (physical units), >= 0 (default 0: off).
        observe_filter: Append the previous step's feedback (:func:`feedback_features`) to the observation.
        h_scale: Scale of the barrier entry, see :func:`feedback_features` [m²], > 0.
        require_filter: Raise ``TypeError`` if no ``SafetyFilter`` is found under ``env``.

    Raises:
        TypeError: For a non-flat observation space with ``observe_filter``, or a missing filter.
        ValueError: For a negative or non-finite ``correction_penalty`` or a non-positive ``h_scale``.
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        *,
        correction_penalty: float = 0.0,
        observe_filter: bool = False,
        h_scale: float = 1.0,
        require_filter: bool = True,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, correction_penalty=correction_penalty,
                                                 observe_filter=observe_filter, h_scale=h_scale,
                                                 require_filter=require_filter)
        gym.Wrapper.__init__(self, env)
        self.correction_penalty = nonnegative(correction_penalty, "correction_penalty")
        self.h_scale = nonnegative(h_scale, "h_scale")
        if self.h_scale == 0.0:
            raise ValueError("h_scale must be > 0, got 0")
        self.observe_filter = bool(observe_filter)
        filt = _find_filter(env)
        if filt is None and require_filter:
            raise TypeError("FilterFeedback needs a SafetyFilter under it (pass require_filter=False to allow none)")
        self.filtered = filt is not None
        params = filt.params if filt is not None else getattr(env.unwrapped, "params", None)
        if params is None:
            raise TypeError(f"{type(env.unwrapped).__name__} has no params; cannot scale the correction")
        self._u_max = np.array([params.robot.v_max, params.robot.omega_max], dtype=np.float64)
        if self.observe_filter:
            self.observation_space = feedback_space(env.observation_space)

    def _observe(self, obs: Any, features: NDArray[np.float32]) -> Any:
        if not self.observe_filter:
            return obs
        return np.concatenate([np.asarray(obs, dtype=np.float32), features])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset the env; the first observation carries :func:`initial_features`."""
        obs, info = self.env.reset(seed=seed, options=options)
        return self._observe(obs, initial_features()), info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step, penalise the correction, and append this step's feedback to the next observation."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.filtered:
            if self.correction_penalty:
                reward = corrected_reward(reward, info["filter_correction"], self.correction_penalty)
            features = feedback_features(info, self._u_max, self.h_scale) if self.observe_filter else None
        else:
            features = initial_features()
        return self._observe(obs, features), reward, terminated, truncated, info


class VectorFilterFeedback(CorrectionPenaltySetter, gym.vector.VectorWrapper):
    """:class:`FilterFeedback` for a vector env under :class:`~cbf_gym.wrappers.vector_filter.VectorSafetyFilter`.

    Reads the filter's info arrays (Gymnasium's vector-info convention: ``filter_*`` with ``_filter_*`` masks) and
    applies :func:`corrected_reward` and :func:`feedback_array` to all worlds at once. A world without filter info
    on a step (being auto-reset, next-step autoreset) gets no penalty and :func:`initial_features`, as a single
    env's first observation does.

    Args:
        env: A ``VectorSafetyFilter`` (or a wrapper of one) with a flat ``Box`` single observation space.
        correction_penalty: k in r − k·‖u_exec − u_prop‖ (physical units), >= 0.
        observe_filter: Append the previous step's feedback to every world's observation.
        h_scale: Scale of the barrier entry [m²], > 0.

    Raises:
        TypeError: For a non-flat observation space with ``observe_filter``, or no ``params`` to scale by.
        ValueError: For a negative or non-finite ``correction_penalty`` or a non-positive ``h_scale``.
    """

    def __init__(self, env: gym.vector.VectorEnv, *, correction_penalty: float = 0.0, observe_filter: bool = False,
                 h_scale: float = 1.0) -> None:
        super().__init__(env)
        self.correction_penalty = nonnegative(correction_penalty, "correction_penalty")
        self.h_scale = nonnegative(h_scale, "h_scale")
        if self.h_scale == 0.0:
            raise ValueError("h_scale must be > 0, got 0")
        self.observe_filter = bool(observe_filter)
        params = getattr(env, "params", None)
        if params is None:
            raise TypeError("VectorFilterFeedback needs a VectorSafetyFilter (an env with .params) under it")
        self._u_max = np.array([params.robot.v_max, params.robot.omega_max], dtype=np.float64)
        if self.observe_filter:
            self.single_observation_space = feedback_space(env.single_observation_space)
            self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)

    def _observe(self, obs: Any, features: NDArray[np.float32]) -> Any:
        if not self.observe_filter:
            return obs
        return np.concatenate([np.asarray(obs, dtype=np.float32), features], axis=1)

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset; every world's feedback entries start at :func:`initial_features`."""
        obs, info = self.env.reset(seed=seed, options=options)
        return self._observe(obs, np.tile(initial_features(), (self.num_envs, 1))), info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Step, penalise each world's correction and append its feedback (batched over worlds)."""
        obs, reward, terminated, truncated, info = self.env.step(actions)
        live = np.asarray(info.get("_filter_correction", np.zeros(self.num_envs, dtype=bool)), dtype=bool)
        if self.correction_penalty and live.any():
            reward = np.where(live, np.asarray(reward, dtype=np.float64)
                              - self.correction_penalty * np.where(live, info["filter_correction"], 0.0), reward)
        features = np.tile(initial_features(), (self.num_envs, 1))
        if self.observe_filter and live.any():
            fb = feedback_array(info["filter_proposed"], info["filter_executed"], info["filter_intervened"],
                                info["filter_min_h"], self._u_max, self.h_scale)
            features[live] = fb[live]
        return self._observe(obs, features), reward, terminated, truncated, info
