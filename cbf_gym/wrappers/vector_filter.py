"""The safety filter for vector envs: :class:`~cbf_gym.SafetyFilter` over N worlds, on the same engine.

``VectorSafetyFilter(envs)`` reads one padded :class:`~cbf_gym.SafetyBatch` per step — from
:meth:`cbf_gym.envs.vector.UnicycleNavVectorEnv.safety_batch`, or stacked from the ``safety_state()`` of
each env of a ``SyncVectorEnv`` of cbf_gym envs — and filters all N proposals in one compiled pass
(:class:`cbf_gym.control.engine.FilterEngine`: rows and tightening for N × (M + W) barriers, the already-safe
shortcut, the exact QP, the maximin fallback and the horizon layer). Each world's executed input and ``filter_*``
info equal those of ``SafetyFilter`` on the same world to round-off. ``clf=True`` adds the paper's relaxed CLF row
(its slack δ exactly eliminated: the kernel solves two 2-variable QPs and keeps the consistent one).
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray

from cbf_gym.control.engine import FALLBACK_NAMES
from cbf_gym.control.horizon_layer import PLAN_KINDS
from cbf_gym.control.predict import Predictor
from cbf_gym.core.certificates import Walls
from cbf_gym.params import Params
from cbf_gym.safety_state import SafetyBatch, SafetyState
from cbf_gym.wrappers.feedback import InterventionPenaltySetter
from cbf_gym.wrappers.filter_core import (
    InfeasibleQPError,
    SolveTimeStats,
    build_engine,
    check_filter_args,
    filter_params,
)
from cbf_gym.wrappers.vector_info import info_kernel, scale_kernel

__all__ = ["VectorSafetyFilter"]

STEP_KEYS = ("filter_proposed", "filter_executed", "filter_correction", "filter_intervened", "filter_slack",
             "filter_min_h", "filter_active", "filter_status", "filter_feasible", "filter_fallback", "filter_plan",
             "filter_plan_clearance")


_STEP_MASK_KEYS = tuple((key, "_" + key) for key in STEP_KEYS)
_PLAN_NAMES = np.array(PLAN_KINDS, dtype="<U8")
_STATUS = np.array(["infeasible", "solved"])  # indexed by the QP's ok


def _frozen(a: NDArray[Any]) -> NDArray[Any]:
    a.setflags(write=False)
    return a


def _world_state(batch: SafetyBatch, i: int) -> SafetyState:
    """World ``i`` of ``batch`` as a SafetyState, as ``batch.state(i)`` but without re-validating (hot path).

    The batch was validated when it was built; its arrays are read-only and the masked rows here are fresh copies.
    """
    om, wm = batch.obstacle_mask[i], batch.wall_mask[i]
    walls = Walls(_frozen(batch.wall_normals[i][wm]), _frozen(batch.wall_offsets[i][wm])) if wm.any() else None
    hints = {name: None if getattr(batch, name, None) is None else _frozen(getattr(batch, name)[i][om])
             for name in ("obstacle_speeds", "obstacle_boxes", "obstacle_rebound")}
    return SafetyState.unchecked(
        time=float(batch.time[i]), robot=batch.robot[i], goal=batch.goal[i], robot_radius=batch.robot_radius,
        lookahead=batch.lookahead, obstacle_positions=_frozen(batch.obstacle_positions[i][om]),
        obstacle_velocities=_frozen(batch.obstacle_velocities[i][om]),
        obstacle_radii=_frozen(batch.obstacle_radii[i][om]), previous_action=batch.previous_action[i], walls=walls,
        v_max=batch.v_max, omega_max=batch.omega_max, dt=batch.dt, **hints)


class VectorSafetyFilter(InterventionPenaltySetter, gym.vector.VectorWrapper):
    """Filter every world's proposed (v, ω) through the CLF-CBF-QP, batched; report what it changed.

    The per-step info holds :class:`~cbf_gym.SafetyFilter`'s ``filter_*`` keys as arrays with a leading
    env axis, in Gymnasium's vector-info convention (each ``key`` has a ``_key`` mask of the worlds it
    describes; a world being auto-reset at this step — next-step autoreset — has none). Two keys change
    form: ``filter_active`` is a bool mask (N, M + W) over the batch's padded rows (obstacle columns,
    then wall columns) instead of a tuple of indices, and string keys (``filter_status``,
    ``filter_fallback``, ``filter_plan``) are numpy string arrays. On a world's final step (terminated
    or truncated) the ``filter_episode_*`` totals are added, masked to those worlds.

    Args:
        env: A Gymnasium vector env with a ``Box(-1, 1, (2,))`` single action space: a
            :class:`cbf_gym.envs.vector.UnicycleNavVectorEnv` (read through ``safety_batch()``) or a
            ``SyncVectorEnv`` of cbf_gym envs (each env's ``safety_state()``, stacked).
        barrier: ``"rear_axle"`` (the paper's) or ``"traditional"``.
        clf: Add the relaxed CLF row and effort term.
        alpha: CBF gain α [1/s] (default ``params.controller.alpha``).
        margin: Extra safe-radius margin [m].
        sampled_data: Tighten every CBF row for the held control (default ``True``).
        params: Parameters; default the env's (``env.unwrapped.params`` or its first env's) or the paper's.
        on_infeasible: ``"fallback"`` (maximin, walls hard), ``"brake"`` or ``"raise"``.
        intervention_penalty: Subtracted from the reward of every intervened step.
        intervention_threshold: Correction above which a step is an intervention.
        horizon: T [s] of the horizon-aware layer, as :class:`~cbf_gym.SafetyFilter`'s (default
            ``params.horizon.horizon``; ``0`` is the one-step filter). One compiled call decides every world
            (:class:`~cbf_gym.control.horizon_layer.HorizonLayer`: verification, search and backup per world
            inside the kernel, each world with its own verified plan).
        predictor: A user obstacle predictor (deep-copied per world, run in Python; default the env's rule,
            compiled).

    Example:
        >>> import gymnasium as gym
        >>> import cbf_gym
        >>> envs = gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=4, vectorization_mode="vector_entry_point")
        >>> envs = cbf_gym.VectorSafetyFilter(envs, horizon=0)
        >>> obs, info = envs.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
        >>> info["filter_executed"].shape, bool(info["_filter_executed"].all())
        ((4, 2), True)
    """

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        *,
        barrier: str = "rear_axle",
        clf: bool = False,
        alpha: float | None = None,
        margin: float = 0.0,
        sampled_data: bool = True,
        params: Params | None = None,
        on_infeasible: str = "fallback",
        intervention_penalty: float = 0.0,
        intervention_threshold: float | None = None,
        horizon: float | None = None,
        predictor: Predictor | None = None,
    ) -> None:
        super().__init__(env)
        space = env.single_action_space
        if not isinstance(space, gym.spaces.Box) or space.shape != (2,):
            raise TypeError(f"VectorSafetyFilter needs a Box single action space of shape (2,), got {space}")
        base_env = env.unwrapped
        subenvs = getattr(base_env, "envs", None)
        if callable(getattr(base_env, "safety_batch", None)):
            self._read = base_env.safety_batch
            self._state: Any = _world_state  # from the batch, which carries the motion hints
            env_params = getattr(base_env, "params", None)
        elif subenvs is not None and all(callable(getattr(e.unwrapped, "safety_state", None)) for e in subenvs):
            self._read = lambda: SafetyBatch.stack([e.unwrapped.safety_state() for e in subenvs])
            self._state = lambda batch, i: subenvs[i].unwrapped.safety_state()
            env_params = getattr(subenvs[0].unwrapped, "params", None)
        else:
            raise TypeError(f"{type(base_env).__name__} has no safety_batch() and is not a SyncVectorEnv of envs "
                            "with safety_state(); VectorSafetyFilter needs one of them")
        check_filter_args(barrier, on_infeasible, intervention_penalty, margin)
        self.params = filter_params(params if params is not None else env_params, alpha=alpha,
                                    intervention_threshold=intervention_threshold, horizon=horizon)
        self.horizon = self.params.horizon.horizon
        self.on_infeasible = on_infeasible
        self.intervention_penalty = float(intervention_penalty)
        n = self.num_envs
        self.layer, self.engine = build_engine(self.params, n, barrier=barrier, margin=margin,
                                               sampled_data=sampled_data, on_infeasible=on_infeasible,
                                               predictor=predictor, clf=bool(clf))
        # the native env hands the engine read-only views of its arrays (no SafetyBatch copies) unless a user
        # predictor needs the batch's states
        view = getattr(base_env, "engine_view", None)
        self._view = view if callable(view) and (self.layer is None or self.layer.predictors is None) else None
        self._u_max = np.array([self.params.robot.v_max, self.params.robot.omega_max])
        mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        self._mode = mode if isinstance(mode, AutoresetMode) else AutoresetMode(mode)
        self.solve_stats = SolveTimeStats()
        self._autoreset = np.zeros(n, dtype=bool)
        self._steps = np.zeros(n, dtype=np.int64)
        self._interventions = np.zeros(n, dtype=np.int64)
        self._infeasible = np.zeros(n, dtype=np.int64)
        self._unverified = np.zeros(n, dtype=np.int64)
        self._correction_sum = np.zeros(n)

    # ------------------------------------------------------------------ episode bookkeeping
    def _reset_episodes(self, rows: NDArray[np.bool_]) -> None:
        if not rows.any():
            return
        for arr in (self._steps, self._interventions, self._infeasible, self._unverified, self._correction_sum):
            arr[rows] = 0
        if self.layer is not None:
            self.layer.reset(rows)

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset the envs (all, or those of ``options["reset_mask"]``) and their episode counters."""
        mask = np.ones(self.num_envs, dtype=bool)
        if options is not None and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"], dtype=bool).copy()
        obs, info = self.env.reset(seed=seed, options=options)
        self._reset_episodes(mask)
        self._autoreset[mask] = False
        return obs, info

    def episode_statistics(self) -> dict[str, NDArray[np.float64]]:
        """The ``filter_episode_*`` totals of every world's current episode so far, arrays (N,)."""
        steps = np.maximum(self._steps, 1)
        return {
            "filter_episode_interventions": self._interventions.astype(np.float64),
            "filter_episode_intervention_rate": self._interventions / steps,
            "filter_episode_infeasible": self._infeasible.astype(np.float64),
            "filter_episode_mean_correction": self._correction_sum / steps,
            "filter_episode_unverified": self._unverified.astype(np.float64),
        }

    # ------------------------------------------------------------------ the filter
    def _proposals(self, actions: Any) -> NDArray[np.float64]:
        try:
            a = np.asarray(actions, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"actions must be {self.num_envs} pairs of numbers") from exc
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {a.shape}")
        out = np.empty((self.num_envs, 2))
        if not scale_kernel(a, self._u_max, out):
            raise ValueError(f"actions must be finite; rows {np.flatnonzero(~np.isfinite(a).all(axis=1)).tolist()} "
                             "are not")
        return out

    def filter(self, actions: Any) -> tuple[NDArray[np.float64], dict[str, Any]]:
        """Safe actions for N proposals without stepping the envs (the episode counters do not move).

        Args:
            actions: Proposed normalised actions, shape (N, 2).

        Returns:
            ``(executed normalised actions (N, 2), per-step filter info as arrays)`` (no ``_key`` masks).

        Raises:
            ValueError: A wrong shape or a NaN/inf proposal.
            InfeasibleQPError: A world's QP has no solution and ``on_infeasible="raise"``.
        """
        return self._filter(actions, ~self._autoreset, count=False)

    def _filter(self, actions: Any, live: NDArray[np.bool_], count: bool) -> tuple[NDArray[np.float64], dict[str, Any]]:
        """:meth:`filter` of the ``live`` worlds; with ``count`` their episode counters take this step."""
        proposed = self._proposals(actions)
        t0 = time.perf_counter()
        if self._view is not None:
            res = self.engine.step(self._view(), proposed, live=live)
        else:
            batch = self._read()
            res = self.engine.step(batch, proposed, live=live,
                                   states=None if self.layer is None else (lambda i: self._state(batch, i)))
        self.solve_stats.add(time.perf_counter() - t0)
        if self.on_infeasible == "raise" and (~res.ok & live).any():
            bad = np.flatnonzero(~res.ok & live).tolist()
            raise InfeasibleQPError(f"safety QP infeasible in worlds {bad}")
        # one compiled pass (at small N the count of numpy calls, not their arithmetic, is the cost); fresh arrays:
        # the info owns them
        n = self.num_envs
        executed, normalised = np.empty((n, 2)), np.empty((n, 2))
        correction, slack, clearance = np.empty(n), np.empty(n), np.empty(n)
        intervened, kind = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.int8)
        active = np.empty(res.active.shape, dtype=np.bool_)
        info_kernel(proposed, res.u, self._u_max, res.ok, res.delta, res.kind, res.clearance, res.active,
                    res.shortcut, live, self.params.controller.intervention_threshold, count, self._steps,
                    self._interventions, self._infeasible, self._unverified, self._correction_sum, executed,
                    normalised, correction, intervened, slack, active, kind, clearance)
        ok = res.ok.copy()
        info = {
            "filter_proposed": proposed,
            "filter_executed": executed,
            "filter_correction": correction,
            "filter_intervened": intervened,
            "filter_slack": slack,
            "filter_min_h": res.min_h.copy(),
            "filter_active": active,
            "filter_status": _STATUS[ok.view(np.int8)],
            "filter_feasible": ok,
            "filter_fallback": FALLBACK_NAMES[res.fallback],
            "filter_plan": _PLAN_NAMES[kind],
            "filter_plan_clearance": clearance,
        }
        return normalised, info

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        """Filter the actions, step the envs with the safe ones, and add the ``filter_*`` info arrays."""
        live = ~self._autoreset
        safe, finfo = self._filter(actions, live, count=True)
        if self._mode is AutoresetMode.NEXT_STEP:
            self._reset_episodes(self._autoreset)  # those worlds start a new episode in this step
        obs, reward, terminated, truncated, info = self.env.step(safe)
        info = dict(info)
        for key, mask_key in _STEP_MASK_KEYS:
            info[key] = finfo[key]
            info[mask_key] = live
        if self.intervention_penalty:
            reward = np.where(live & finfo["filter_intervened"], reward - self.intervention_penalty, reward)
        done = np.logical_or(terminated, truncated)
        final = done & live
        if final.any():
            for key, value in self.episode_statistics().items():
                info[key] = value
                info["_" + key] = final
        if self._mode is AutoresetMode.NEXT_STEP:
            self._autoreset = done  # (a fresh array, nobody else holds it)
        else:
            self._reset_episodes(final)
        return obs, reward, terminated, truncated, info
