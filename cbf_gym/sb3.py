"""Stable-Baselines3 face of the vector envs: :class:`VecEnvAdapter`, a Gymnasium vector env as an SB3 ``VecEnv``.

SB3 is an extra (``pip install cbf-gym[rl]``): nothing in ``import cbf_gym`` imports this module.

Example:
    >>> import gymnasium as gym
    >>> import cbf_gym
    >>> from cbf_gym.sb3 import VecEnvAdapter
    >>> envs = gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=4, vectorization_mode="vector_entry_point")
    >>> venv = VecEnvAdapter(cbf_gym.VectorSafetyFilter(envs, horizon=0))
    >>> venv.seed(0)
    [0, 1, 2, 3]
    >>> obs = venv.reset()
    >>> obs, rewards, dones, infos = venv.step(venv.action_space.sample()[None].repeat(4, axis=0))
    >>> obs.shape, rewards.dtype, len(infos), "filter_executed" in infos[0]
    ((4, 35), dtype('float32'), 4, True)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

__all__ = ["VecEnvAdapter"]

_NEXT_STEP, _SAME_STEP = "NextStep", "SameStep"


def _mode_name(venv: Any) -> str:
    mode = venv.metadata.get("autoreset_mode", _NEXT_STEP)
    return str(getattr(mode, "value", mode))


class VecEnvAdapter(VecEnv):
    """A Gymnasium 1.x vector env (``UnicycleNavVectorEnv``, with or without ``VectorSafetyFilter``) as an SB3 VecEnv.

    SB3 expects same-step autoreset: a world that ends is reset inside ``step``, its last observation
    goes to ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]`` tells a
    truncation from a termination. With a next-step-autoreset env (the default of ``SyncVectorEnv``
    and ``UnicycleNavVectorEnv``) the adapter resets the ended worlds at once with
    ``reset(options={"reset_mask": done})``; with a same-step env it reads ``final_obs``/``final_info``.
    The vector info (arrays with ``_key`` masks) becomes one dict per world, so the filter's per-step
    keys and its ``filter_episode_*`` totals (on final steps) reach ``VecMonitor(info_keywords=...)``.

    Attributes and methods (``get_attr``, ``set_attr``, ``env_method``) go to each sub-env of a
    ``SyncVectorEnv``; a native vector env has no sub-envs, so they go to the vector env itself, once,
    and the answer is repeated for every index asked.

    Args:
        venv: The Gymnasium vector env.
    """

    def __init__(self, venv: Any) -> None:
        self.venv = venv
        self._mode = _mode_name(venv)
        if self._mode not in (_NEXT_STEP, _SAME_STEP):
            raise ValueError(f"VecEnvAdapter needs next-step or same-step autoreset, got {self._mode!r}")
        self._subenvs: Sequence[Any] | None = getattr(venv.unwrapped, "envs", None)
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: NDArray[Any] | None = None
        self._layouts: dict[tuple[str, ...], tuple[tuple[str, str], ...]] = {}  # info keys → (key, mask key) pairs

    # ------------------------------------------------------------------ info conversion
    def _split(self, info: dict[str, Any]) -> list[dict[str, Any]]:
        """Gymnasium's dict of arrays with ``_key`` masks → one dict per world (Python scalars, rows as arrays).

        Keys every world has are zipped into the dicts at C speed; masked keys (episode ends) are added after.
        """
        layout = tuple(info)
        pairs = self._layouts.get(layout)
        if pairs is None:  # a new set of keys: which carry values, and their masks (the set rarely changes)
            if len(self._layouts) > 64:
                self._layouts.clear()
            pairs = self._layouts[layout] = tuple(
                (key, "_" + key) for key in layout if key[:1] != "_" and key not in ("final_obs", "final_info"))
        keys: list[str] = []
        cols: list[Any] = []
        partial: list[tuple[str, Any, list[bool]]] = []
        seen: dict[int, list[bool] | None] = {}  # id(mask) → its flags, None when all set (filters share one mask)
        n = self.num_envs
        for key, mask_key in pairs:
            value = info[key]
            if isinstance(value, np.ndarray):  # (lists: far cheaper to walk than numpy scalars at small N)
                value = value.tolist() if value.ndim == 1 else list(value)
            elif isinstance(value, dict):  # a nested vector info
                value = self._split(value)
            if len(value) != n:
                raise ValueError(f"info[{key!r}] has {len(value)} entries for {n} worlds")
            mask = info.get(mask_key)
            if mask is None:
                flags = None
            elif id(mask) in seen:
                flags = seen[id(mask)]
            else:
                flags = np.asarray(mask).tolist()
                flags = seen[id(mask)] = None if all(flags) else flags
            if flags is None:
                keys.append(key)
                cols.append(value)
            else:
                partial.append((key, value, flags))
        # (lengths checked above: zip without strict, ~2 µs less at N = 8)
        rows = zip(*cols, strict=False) if cols else [() for _ in range(self.num_envs)]
        out = [dict(zip(keys, row, strict=False)) for row in rows]
        for key, value, flags in partial:
            for d, x, f in zip(out, value, flags, strict=True):
                if f:
                    d[key] = x
        return out

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> VecEnvObs:
        """Reset every world (with the seeds of :meth:`seed` and the options of ``set_options``, if given)."""
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] if self._options and self._options[0] else None
        obs, info = self.venv.reset(seed=seeds, options=options)
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = self._split(info)
        return obs

    def step_async(self, actions: NDArray[Any]) -> None:
        """Store the actions for :meth:`step_wait`."""
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step every world; reset the ones that ended (same-step autoreset, SB3's convention)."""
        if self._actions is None:
            raise RuntimeError("step_async must be called before step_wait")
        obs, rewards, terminated, truncated, info = self.venv.step(self._actions)
        self._actions = None
        terminated, truncated = np.asarray(terminated, dtype=bool), np.asarray(truncated, dtype=bool)
        dones = terminated | truncated
        infos = self._split(info)
        if dones.any():
            ended = np.flatnonzero(dones)
            if self._mode == _SAME_STEP:
                final_obs = info["final_obs"]
                finals = self._split(info.get("final_info", {}))
                for i in ended.tolist():
                    infos[i].update(finals[i])
                    infos[i]["terminal_observation"] = final_obs[i]
            else:
                obs = np.array(obs, copy=True)
                for i in ended.tolist():
                    infos[i]["terminal_observation"] = obs[i].copy()
                reset_obs, reset_info = self.venv.reset(options={"reset_mask": dones})
                obs[dones] = reset_obs[dones]
                self.reset_infos = self._split(reset_info)
            for i in ended.tolist():
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, np.asarray(rewards, dtype=np.float32), dones, infos

    def close(self) -> None:
        """Close the vector env."""
        self.venv.close()

    def get_images(self) -> Sequence[NDArray[Any] | None]:
        """Not supported per world: ``[None] * num_envs`` (use ``venv.render()``)."""
        return [None] * self.num_envs

    def _vector_attr(self, name: str) -> Any:
        """``name`` from the outermost vector wrapper that has it, down to the unwrapped vector env."""
        env = self.venv
        while True:
            if name in vars(env) or hasattr(type(env), name):
                return getattr(env, name)
            inner = getattr(env, "env", None)
            if inner is None or inner is env:
                return getattr(env, name)  # raises AttributeError naming it
            env = inner

    def _targets(self, indices: VecEnvIndices) -> tuple[list[int], list[Any] | None]:
        idx = list(self._get_indices(indices))
        return idx, None if self._subenvs is None else [self._subenvs[i] for i in idx]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Attribute ``attr_name`` of each sub-env (or of the native vector env, repeated)."""
        idx, envs = self._targets(indices)
        if envs is None:
            return [self._vector_attr(attr_name)] * len(idx)
        return [e.get_wrapper_attr(attr_name) for e in envs]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set ``attr_name`` on each sub-env (or once on the native vector env)."""
        _, envs = self._targets(indices)
        if envs is None:
            setattr(self.venv.unwrapped, attr_name, value)
            return
        for e in envs:
            e.set_wrapper_attr(attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call ``method_name`` on each sub-env (or once on the native vector env, the answer repeated)."""
        idx, envs = self._targets(indices)
        if envs is None:
            result = self._vector_attr(method_name)(*method_args, **method_kwargs)
            return [result] * len(idx)
        return [e.get_wrapper_attr(method_name)(*method_args, **method_kwargs) for e in envs]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """Whether each sub-env is wrapped with ``wrapper_class`` (always ``False`` for a native vector env)."""
        idx, envs = self._targets(indices)
        if envs is None:
            return [False] * len(idx)
        return [is_wrapped(e, wrapper_class) for e in envs]

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return indices
