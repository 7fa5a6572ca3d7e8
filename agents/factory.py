"""Env factory (training, evaluation): env → SafetyFilter → FilterFeedback → [ResidualAction] → EpisodeCost → Monitor.

The order matters: the filter must see the policy's raw proposal (so it sits right on the env),
:class:`~cbf_gym.wrappers.feedback.FilterFeedback` reads the filter's per-step info (so it sits right on the
filter), and ``Monitor(info_keywords=...)`` reads the info of an episode's final step only, so everything it
logs must be an episode total by then: the filter's ``filter_episode_*`` keys and this module's
``episode_cost`` / ``episode_collisions``. Monitor's return is the reward the learner saw (penalties included).

:func:`parse_env_kwargs` reads the CLIs' ``--env-kwargs key=value ...`` (RL Baselines3 Zoo's flag).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Sequence
from typing import Any, SupportsFloat

import gymnasium as gym
import yaml

import cbf_gym  # noqa: F401  (registers the envs)
from cbf_gym.wrappers.feedback import FilterFeedback
from cbf_gym.wrappers.safety_filter import EPISODE_KEYS, SafetyFilter

__all__ = ["MONITOR_KEYS", "EpisodeCost", "env_factory", "make_env", "merge_level", "parse_env_kwargs", "parse_value",
           "validate_env_id", "validate_filter_kwargs"]

COST_KEYS = ("episode_cost", "episode_collisions", "is_success")
MONITOR_KEYS: tuple[str, ...] = COST_KEYS + EPISODE_KEYS


class EpisodeCost(gym.Wrapper[Any, Any, Any, Any]):
    """Sum ``info["cost"]`` and collisions over an episode; report them on its final step.

    Adds ``episode_cost`` and ``episode_collisions`` (and, without a filter, zero ``filter_episode_*``
    keys, so the same Monitor columns exist with and without the filter).
    """

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        self._cost = 0.0
        self._collisions = 0
        self._filtered = _has_filter(env)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        """Reset the env and the totals."""
        self._cost, self._collisions = 0.0, 0
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Step and accumulate."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._cost += float(info.get("cost", 0.0))
        self._collisions += int(bool(info.get("collision", False)))
        if terminated or truncated:
            info["episode_cost"] = self._cost
            info["episode_collisions"] = float(self._collisions)
            info.setdefault("is_success", False)
            if not self._filtered:
                for key in EPISODE_KEYS:
                    info.setdefault(key, 0.0)
        return obs, reward, terminated, truncated, info


def _has_filter(env: gym.Env[Any, Any]) -> bool:
    while isinstance(env, gym.Wrapper):
        if isinstance(env, SafetyFilter):
            return True
        env = env.env
    return False


def parse_value(text: str) -> Any:
    """One ``--env-kwargs`` / ``--set`` value as a YAML scalar (or flow list/map); ``1e-4`` reads as a float.

    Example:
        >>> [parse_value(t) for t in ("0", "0.25", "1e-4", "true", "null", "[0.2, 0.4]", "crossing")]
        [0, 0.25, 0.0001, True, None, [0.2, 0.4], 'crossing']
    """
    try:
        parsed = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"cannot parse value {text!r} as YAML: {exc}") from exc
    if isinstance(parsed, str):  # YAML 1.1 reads "1e-4" (no dot) as a string
        try:
            return float(parsed)
        except ValueError:
            return parsed
    return parsed


def parse_env_kwargs(items: Sequence[str] | None, flag: str = "--env-kwargs") -> dict[str, Any]:
    """``["level=0", "max_speed=0.25"]`` → ``{"level": 0, "max_speed": 0.25}`` (values via :func:`parse_value`).

    ``key=value`` is the documented form; RL Baselines3 Zoo's own ``key:value`` is accepted too (the key is an
    identifier, so the first ``=`` — or, without one, the first ``:`` — separates it).

    Args:
        items: ``key=value`` strings.
        flag: The flag's name, for error messages.

    Raises:
        ValueError: For an item without ``=``/``:``, an empty or non-identifier key, a repeated key, or a value
            YAML cannot read.

    Example:
        >>> parse_env_kwargs(["level=2", "max_speed=0.25", "motion:bouncing"])
        {'level': 2, 'max_speed': 0.25, 'motion': 'bouncing'}
    """
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key.strip().isidentifier():
            key, sep, value = item.partition(":")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise ValueError(f"{flag} expects key=value pairs such as level=0 or max_speed=0.25, got {item!r}")
        if key in out:
            raise ValueError(f"{flag}: {key!r} given twice")
        try:
            out[key] = parse_value(value)
        except ValueError as exc:
            raise ValueError(f"{flag} {key}: {exc}") from exc
    return out


def merge_level(env_kwargs: dict[str, Any], level: int | None) -> dict[str, Any]:
    """``env_kwargs`` with ``--level`` (an alias of ``--env-kwargs level=N``) merged in.

    Raises:
        ValueError: If both give a level and they differ.
    """
    if level is None:
        return env_kwargs
    if "level" in env_kwargs and env_kwargs["level"] != level:
        raise ValueError(f"--level {level} contradicts --env-kwargs level={env_kwargs['level']}")
    return {**env_kwargs, "level": level}


def validate_filter_kwargs(filter_kwargs: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming any key :class:`cbf_gym.SafetyFilter` does not accept (e.g. ``horizon``)."""
    accepted = set(inspect.signature(SafetyFilter.__init__).parameters) - {"self", "env"}
    unknown = sorted(set(filter_kwargs) - accepted)
    if unknown:
        hint = " (the horizon layer has not landed in this SafetyFilter)" if "horizon" in unknown else ""
        raise ValueError(f"SafetyFilter does not accept {unknown}{hint}; it accepts {sorted(accepted)}")


def validate_env_id(env_id: str) -> None:
    """Raise ``ValueError`` naming ``env_id`` if it is not registered."""
    if env_id not in gym.registry:
        known = sorted(k for k in gym.registry if k.startswith("cbf_gym/"))
        raise ValueError(f"unknown env id {env_id!r}; registered cbf_gym ids: {known}")


def make_env(
    env_id: str,
    *,
    filtered: bool,
    env_kwargs: dict[str, Any] | None = None,
    filter_kwargs: dict[str, Any] | None = None,
    feedback_kwargs: dict[str, Any] | None = None,
    monitor: bool = False,
    monitor_file: str | None = None,
    residual: dict[str, Any] | None = None,
) -> gym.Env[Any, Any]:
    """Build one env in the right order.

    Args:
        env_id: A registered id, e.g. ``"cbf_gym/UnicycleNav-v0"``.
        filtered: Wrap in :class:`cbf_gym.SafetyFilter`.
        env_kwargs: Passed to ``gym.make``.
        filter_kwargs: Passed to :class:`cbf_gym.SafetyFilter`.
        feedback_kwargs: Passed to :class:`~cbf_gym.wrappers.feedback.FilterFeedback` (``correction_penalty``,
            ``observe_filter``); the wrapper is added if either is set. Unfiltered, the penalty is 0 and the
            feedback entries stay constant, so a filter-observing policy can be evaluated without its filter.
        monitor: Add SB3's ``Monitor`` with :data:`MONITOR_KEYS` (needs the ``rl`` extra).
        monitor_file: Monitor CSV path prefix (``None``: in memory only).
        residual: Keyword arguments of :class:`agents.residual.ResidualAction` (``base``, ``scale``): the learner
            acts as a residual on a nominal controller, above the filter and its feedback (``None``: off).

    Returns:
        The wrapped env.
    """
    validate_env_id(env_id)
    if filtered and filter_kwargs:
        validate_filter_kwargs(filter_kwargs)
    env = gym.make(env_id, **(env_kwargs or {}))
    if _has_filter(env):  # a Safe… id comes with the filter: never stack a second one, never drop it silently
        plain = env_id.replace("/Safe", "/", 1)
        if not filtered:
            env.close()
            raise ValueError(f"{env_id} comes with the SafetyFilter; for an unfiltered env use the plain id {plain}")
        if filter_kwargs:
            env.close()
            raise ValueError(f"{env_id} comes with the SafetyFilter at its defaults; to set filter options "
                             f"({sorted(filter_kwargs)}) use the plain id {plain} with the filter on")
    elif filtered:
        env = SafetyFilter(env, **(filter_kwargs or {}))
    fb = {k: v for k, v in (feedback_kwargs or {}).items() if v}
    if fb:
        env = FilterFeedback(env, require_filter=filtered, **fb)
    if residual is not None:
        from agents.residual import ResidualAction

        env = ResidualAction(env, **residual)
    env = EpisodeCost(env)
    if monitor:
        from stable_baselines3.common.monitor import Monitor

        env = Monitor(env, filename=monitor_file, info_keywords=MONITOR_KEYS)
    return env


def env_factory(env_id: str, **kwargs: Any) -> Callable[[], gym.Env[Any, Any]]:
    """A zero-argument constructor for vectorised envs (``make_vec_env`` / ``SubprocVecEnv``)."""
    validate_env_id(env_id)

    def _make() -> gym.Env[Any, Any]:
        return make_env(env_id, **kwargs)

    return _make
