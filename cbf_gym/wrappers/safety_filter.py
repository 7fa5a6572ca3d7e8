"""The safety filter: a Gymnasium wrapper that projects any policy's (v, ω) through the CLF-CBF-QP.

The policy's action (in the env's normalised ``Box(-1, 1, (2,))``) is read as a proposal
u_prop = a · (v_max, ω_max); the filter solves

    min (u − u_prop)ᵀQ(u − u_prop)   s.t.   one CBF row per obstacle and wall, the input box

on ``env.unwrapped.safety_state()`` and executes the minimally invasive safe input instead. With
``clf=True`` the QP gains the paper's relaxed CLF row and ½uᵀHu, so the paper's controller is this
filter fed with the previous control as its proposal.

The action space the policy sees is unchanged, and a learner keeps (and learns from) its own
*proposed* action: SB3 stores the action it sampled, not the executed one. What the filter did is in
``info`` (flat ``filter_*`` keys, see :class:`SafetyFilter`).
"""

from __future__ import annotations

import math
import time
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.controllers import CLFCBFQP
from cbf_gym.control.engine import one_world
from cbf_gym.control.horizon_layer import PLAN_KINDS
from cbf_gym.control.plan_geometry import body_centres
from cbf_gym.control.predict import Predictor
from cbf_gym.core.inputs import clipped_action
from cbf_gym.core.step_info import StepInfo
from cbf_gym.params import Params
from cbf_gym.wrappers.feedback import (
    CorrectionPenaltySetter,
    InterventionPenaltySetter,
    corrected_reward,
    feedback_features,
    feedback_space,
    initial_features,
    nonnegative,
)
from cbf_gym.wrappers.filter_core import (
    _FALLBACK_NAMES,
    EPISODE_KEYS,
    InfeasibleQPError,
    SolveTimeStats,
    build_engine,
    check_filter_args,
    filter_params,
    sampled_data_drift,
)

__all__ = ["EPISODE_KEYS", "InfeasibleQPError", "SafetyFilter", "SolveTimeStats", "sampled_data_drift"]  # re-exported

class SafetyFilter(CorrectionPenaltySetter, InterventionPenaltySetter,
                   gym.Wrapper[Any, NDArray[np.float32], Any, NDArray[np.float32]], gym.utils.RecordConstructorArgs):
    """Project every proposed (v, ω) through the CLF-CBF-QP and report what it changed.

    Per-step ``info`` keys:

    ==================================  ====================================================================
    ``filter_proposed``                 the policy's proposal, physical (v [m/s], ω [rad/s])
    ``filter_executed``                 what the env executed, physical (v [m/s], ω [rad/s])
    ``filter_correction``               ‖executed − proposed‖ (physical units)
    ``filter_intervened``               correction > ``intervention_threshold``
    ``filter_slack``                    CLF relaxation δ (0 without ``clf``)
    ``filter_min_h``                    smallest barrier value at the step's start [m² obstacles, m walls]
    ``filter_active``                   indices of the active barrier rows (obstacles, then walls)
    ``filter_status``                   solver status (``"solved"``, ``"infeasible"``, ...)
    ``filter_feasible``                 the QP was solved and its answer executed
    ``filter_fallback``                 ``""`` or the fallback used (``"maximin"`` / ``"brake"``)
    ``filter_plan``                     what the horizon layer executed: ``"qp"`` (the QP's answer, verified),
                                        ``"searched"``, ``"backup"`` (the last verified plan) or ``"none"``
                                        (no verified plan; always ``"none"`` with ``horizon=0``)
    ``filter_plan_clearance``           worst predicted clearance of the executed plan over T [m] (NaN with
                                        ``horizon=0``)
    ==================================  ====================================================================

    On the final step of an episode (terminated or truncated) also ``filter_episode_interventions``,
    ``filter_episode_intervention_rate``, ``filter_episode_infeasible`` and
    ``filter_episode_mean_correction`` and ``filter_episode_unverified`` (steps whose plan was
    ``"none"``), for ``Monitor(info_keywords=...)``. Solve times go to
    :attr:`solve_stats`.

    Args:
        env: An env whose ``unwrapped`` has ``safety_state()`` (every cbf_gym env) and a
            ``Box(-1, 1, (2,))`` action space.
        barrier: CBF kind: ``"rear_axle"`` (the paper's) or ``"traditional"`` (Remark 2).
        clf: Add the paper's relaxed CLF row and effort term (the paper's controller), solved exactly by the
            compiled engine (δ eliminated: two 2-variable QPs) unless ``backend`` names a solver.
        alpha: CBF gain α [1/s] (default: ``params.controller.alpha``).
        margin: Extra safe-radius margin [m] (default 0).
        sampled_data: Tighten every CBF row for the held control so that h ≥ 0 at a step's start
            implies h ≥ 0 throughout the step (default ``True``; see
            :meth:`cbf_gym.CLFCBFQP.tightening`). ``False`` gives the plain continuous-time CBF.
        backend: ``"daqp"`` or ``"osqp"``: solve the QP with that solver (:class:`~cbf_gym.CLFCBFQP`) and hand
            its answer to the engine; default ``None``: the engine's exact compiled solve.
        params: Parameters; default: the env's (``env.unwrapped.params``) or the paper's.
        on_infeasible: ``"fallback"`` (maximin input, walls hard; never worse than braking),
            ``"brake"`` (execute (0, 0)) or ``"raise"`` (:class:`InfeasibleQPError`).
        intervention_penalty: Subtracted from the reward on every intervened step (default 0).
        intervention_threshold: Correction above which a step counts as an intervention
            (default: ``params.controller.intervention_threshold``).
        horizon: T [s] of the horizon-aware layer (:mod:`cbf_gym.control.horizon_layer`): the QP's
            answer is executed only if it starts a plan verified collision-free for T against the
            predicted obstacles, else a searched input or the last verified plan. ``0`` is the paper's
            one-step filter; default ``params.horizon.horizon``.
        predictor: Obstacle predictor of the layer (default: the env's sampled-motion rule,
            :class:`cbf_gym.control.predict.ReflectingPredictor`).
        correction_penalty: k [reward per unit of correction] in r − k·‖u_exec − u_prop‖ (physical units,
            exactly ``filter_correction``), a graded alternative to ``intervention_penalty``; default 0 (off).
        observe_filter: Append what the filter did on the previous step to the observation
            (:func:`cbf_gym.wrappers.feedback.feedback_features`: correction in normalised units, intervened flag,
            tanh of the smallest barrier value); the observation space grows by 4 entries. Default ``False``.
        render_overlay: Draw on the env's rendered frames what the filter did: the proposed action (a ghost arrow),
            the executed one, the obstacles whose rows were active and the verified plan's path over T
            (:func:`cbf_gym.viz.overlay.draw_filter_overlay`; the env must render, e.g. ``render_mode="rgb_array"``).
            Default ``False``.

    Example:
        >>> import gymnasium as gym
        >>> import cbf_gym
        >>> env = cbf_gym.SafetyFilter(gym.make("cbf_gym/PaperStatic-v0"))
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> sorted(k for k in info if k.startswith("filter_"))[:3]
        ['filter_active', 'filter_correction', 'filter_executed']
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        *,
        barrier: str = "rear_axle",
        clf: bool = False,
        alpha: float | None = None,
        margin: float = 0.0,
        sampled_data: bool = True,
        backend: str | None = None,
        params: Params | None = None,
        on_infeasible: str = "fallback",
        intervention_penalty: float = 0.0,
        intervention_threshold: float | None = None,
        horizon: float | None = None,
        predictor: Predictor | None = None,
        correction_penalty: float = 0.0,
        observe_filter: bool = False,
        render_overlay: bool = False,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, barrier=barrier, clf=clf, alpha=alpha, margin=margin, sampled_data=sampled_data, backend=backend,
            params=params,
            on_infeasible=on_infeasible, intervention_penalty=intervention_penalty,
            intervention_threshold=intervention_threshold, horizon=horizon, predictor=predictor,
            correction_penalty=correction_penalty, observe_filter=observe_filter, render_overlay=render_overlay,
        )
        gym.Wrapper.__init__(self, env)
        space = env.action_space
        if not isinstance(space, gym.spaces.Box) or space.shape != (2,):
            raise TypeError(f"SafetyFilter needs a Box action space of shape (2,), got {space}")
        if not callable(getattr(env.unwrapped, "safety_state", None)):
            raise TypeError(f"{type(env.unwrapped).__name__} has no safety_state(); SafetyFilter needs one")
        check_filter_args(barrier, on_infeasible, intervention_penalty, margin)
        self.params = filter_params(params if params is not None else getattr(env.unwrapped, "params", None),
                                    alpha=alpha, intervention_threshold=intervention_threshold, horizon=horizon,
                                    backend=backend)
        solver = self.params.solver
        self.horizon = self.params.horizon.horizon
        self.margin = float(margin)
        self.sampled_data = bool(sampled_data)
        self.on_infeasible = on_infeasible
        self.intervention_penalty = float(intervention_penalty)
        self.correction_penalty = nonnegative(correction_penalty, "correction_penalty")
        self.observe_filter = bool(observe_filter)
        self.render_overlay = bool(render_overlay)
        if self.render_overlay and not callable(getattr(env.unwrapped, "set_render_overlay", None)):
            raise TypeError(f"render_overlay=True needs an env with set_render_overlay(), "
                            f"{type(env.unwrapped).__name__} has none")
        if self.observe_filter:
            self.observation_space = feedback_space(env.observation_space)
        self.barrier = barrier
        self.use_clf = bool(clf)
        # The default path is the compiled engine alone (the CLF row included, solved exactly there); an explicit
        # backend= solves the QP with CLFCBFQP (daqp/OSQP) and hands its answer to the engine, which adds the
        # fallback and the layer.
        self.qp_path = backend is not None
        self.controller = self._build_controller(solver.max_barriers) if self.qp_path else None
        self.layer, self.engine = build_engine(self.params, 1, barrier=barrier, margin=self.margin,
                                               sampled_data=self.sampled_data, on_infeasible=on_infeasible,
                                               predictor=predictor, clf=self.use_clf and not self.qp_path)
        self._u_max = np.array([self.params.robot.v_max, self.params.robot.omega_max])
        self._box = (float(self.params.robot.v_max), float(self.params.robot.omega_max))  # [m/s], [rad/s]
        self._base = env.unwrapped  # (a wrapper chain's unwrapped is a property walk: read it once)
        self._lean = (not self.qp_path and (self.layer is None or self.layer.predictors is None)
                      and callable(getattr(self._base, "engine_view", None)))
        self.solve_stats = SolveTimeStats()
        self._reset_episode()

    def _build_controller(self, max_barriers: int) -> CLFCBFQP:
        return CLFCBFQP(self.params, barrier=self.barrier, clf=self.use_clf, margin=self.margin,
                        max_barriers=max_barriers, shortcut=True, sampled_data=self.sampled_data)

    def _ensure_capacity(self, n_barriers: int) -> None:
        """Grow the QP layout (a new solver, set up once more) if a scene has more barriers than rows."""
        if self.controller is not None and n_barriers > self.controller.max_barriers:
            self.controller = self._build_controller(max(n_barriers, 2 * self.controller.max_barriers))

    # ------------------------------------------------------------------ episode bookkeeping
    def _reset_episode(self) -> None:
        self._steps = 0
        self._interventions = 0
        self._infeasible = 0
        self._correction_sum = 0.0
        self._unverified = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset the env, the solver's warm start and the episode counters."""
        obs, info = self.env.reset(seed=seed, options=options)
        if self.controller is not None:
            self.controller.reset()
        if self.layer is not None:
            self.layer.reset()
        self._reset_episode()
        if self.observe_filter:
            obs = np.concatenate([np.asarray(obs, dtype=np.float32), initial_features()])
        if self.render_overlay:
            self.env.unwrapped.set_render_overlay(None)
        return obs, info

    # ------------------------------------------------------------------ the filter
    def filter(self, action: Any) -> tuple[NDArray[np.float64], dict[str, Any]]:
        """Compute the safe action for a proposal without stepping the env.

        Args:
            action: Proposed normalised action, shape (2,).

        Returns:
            ``(executed normalised action, per-step filter info)``.

        Raises:
            ValueError: For a NaN/inf or wrongly shaped proposal.
            InfeasibleQPError: When the QP fails and ``on_infeasible="raise"``.
        """
        a0, a1 = clipped_action(action)
        vmax, wmax = self._box
        p = np.array((a0 * vmax, a1 * wmax))
        proposed = p[None]
        base = self._base
        if self._lean:  # the env hands the engine views of its arrays (no SafetyState is built)
            world, given, states, slack, qp_time = base.engine_view(), None, None, 0.0, 0.0
        else:
            s = base.safety_state()
            given, slack, qp_time = self._solve_qp(s, p) if self.qp_path else (None, 0.0, 0.0)
            world, states = one_world(s), (lambda i: s)
        t0 = time.perf_counter()
        res = self.engine.step(world, proposed, given=given, states=states)
        self.solve_stats.add(time.perf_counter() - t0 + qp_time)
        ok = bool(res.ok[0])
        if self.engine.clf:
            slack = float(res.delta[0])
        if not ok:
            if self.on_infeasible == "raise":
                raise InfeasibleQPError(f"safety QP infeasible at t = {base.safety_state().time:.2f} s")
            slack = float("nan")
        executed = res.u[0].copy()
        plan, plan_clearance = "none", float("nan")
        if self.layer is not None:
            plan, plan_clearance = PLAN_KINDS[res.kind[0]], float(res.clearance[0])
        ux, uw = executed.tolist()  # Python floats: numpy scalar arithmetic costs more than the math
        correction = math.hypot(ux - a0 * vmax, uw - a1 * wmax)
        active = () if res.shortcut[0] else tuple(np.flatnonzero(res.active[0]).tolist())
        info = {
            "filter_proposed": p,
            "filter_executed": executed,
            "filter_correction": correction,
            "filter_intervened": bool(correction > self.params.controller.intervention_threshold),
            "filter_slack": slack,
            "filter_min_h": float(res.min_h[0]),
            "filter_active": active,
            "filter_status": "solved" if ok else "infeasible",
            "filter_feasible": ok,
            "filter_fallback": _FALLBACK_NAMES[res.fallback[0]],
            "filter_plan": plan,
            "filter_plan_clearance": plan_clearance,
        }
        return np.array((ux / vmax, uw / wmax)), info

    def plan_path(self) -> NDArray[np.float64] | None:
        """Robot-centre points (x [m], y [m]) of the plan the last step started, shape (S + 1, 2).

        Its executed input, then the verified backup over T; ``None`` without a layer or before a step.
        """
        if self.layer is None or self.engine.track is None or self.layer.plan_k[0] < 0:
            return None
        s = self.env.unwrapped.safety_state()
        inputs = np.concatenate((self.engine.result.u[:1], self.layer.plan(0)))[None]
        q, _ = body_centres(inputs, self.params.sim.dt, self.params.robot.lookahead)
        z = complex(s.robot[0], s.robot[1]) + np.exp(1j * s.robot[2]) * q[0]
        return np.stack((z.real, z.imag), axis=-1)

    def _solve_qp(self, s: Any, proposed: NDArray[np.float64]) -> tuple[tuple[Any, Any], float, float]:
        """Solve on the QP path (the CLF row, or an explicit ``backend``) for the engine's ``given``.

        Returns:
            ``((u (1, 2), ok (1,)), slack δ, solve time [s])``; u is NaN where the QP failed (the engine then
            falls back).
        """
        assert self.controller is not None
        n_barriers = s.obstacle_radii.shape[0] + (0 if s.walls is None else len(s.walls))
        if n_barriers > self.controller.max_barriers:
            self._ensure_capacity(n_barriers)
        res = self.controller.solve(s.robot, s.goal, s.obstacle_positions, s.obstacle_velocities,
                                    s.obstacle_radii, proposed, s.walls)
        u = np.asarray(res.u, dtype=np.float64).reshape(1, 2) if res.ok else np.full((1, 2), np.nan)
        return (u, np.array([bool(res.ok)])), float(res.delta) if res.ok else float("nan"), res.solve_time

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Filter ``action``, step the env with the safe action, and add the ``filter_*`` info."""
        safe, finfo = self.filter(action)
        if self.render_overlay:
            self.env.unwrapped.set_render_overlay(finfo, self.plan_path())
        obs, reward, terminated, truncated, info = self.env.step(safe)
        self._steps += 1
        self._interventions += int(finfo["filter_intervened"])
        self._infeasible += int(not finfo["filter_feasible"])
        self._correction_sum += finfo["filter_correction"]
        self._unverified += int(finfo["filter_plan"] == "none")
        if finfo["filter_intervened"] and self.intervention_penalty:
            reward = float(reward) - self.intervention_penalty
        if self.correction_penalty:
            reward = corrected_reward(reward, finfo["filter_correction"], self.correction_penalty)
        if self.observe_filter:
            obs = np.concatenate([np.asarray(obs, dtype=np.float32), feedback_features(finfo, self._u_max)])
        info = info if type(info) is StepInfo else StepInfo(info)  # SB3 deep-copies every info: keep that cheap
        info.update(finfo)
        if terminated or truncated:
            info.update(self.episode_statistics())
        return obs, reward, terminated, truncated, info

    def episode_statistics(self) -> dict[str, float]:
        """The ``filter_episode_*`` totals of the current episode so far."""
        n = max(self._steps, 1)
        return {
            "filter_episode_interventions": float(self._interventions),
            "filter_episode_intervention_rate": self._interventions / n,
            "filter_episode_infeasible": float(self._infeasible),
            "filter_episode_mean_correction": self._correction_sum / n,
            "filter_episode_unverified": float(self._unverified),
        }

