r"""Lagrangian constraints for any SB3 learner: a per-episode cost limit ``d`` with a learned multiplier λ ≥ 0.

The constrained problem is ``max_π J_r(π)  s.t.  J_c(π) ≤ d`` and its Lagrangian relaxation
``max_π min_{λ≥0} J_r(π) − λ·(J_c(π) − d)``, solved the way the Safety-Gymnasium / OmniSafe baselines
(PPO-Lag, SAC-Lag) do: the learner maximises the shaped reward while λ follows the constraint violation.

Cost signals and the units of the limit ``d`` (``--constraint SIGNAL:D``), with ``c_t`` the per-step cost:

* ``collision``: ``c_t = info["cost"]`` (1 on a collision step, else 0). ``J_c`` is the mean over episodes of
  ``Σ_t c_t`` [collision steps per episode]; the env ends an episode on its first collision by default, so
  ``collision:0.01`` reads "at most 1 % of episodes collide".
* ``intervention``: ``c_t = 1`` when the safety filter changed the action (``info["filter_intervened"]``).
  ``J_c`` is the mean over episodes of ``(1/T) Σ_t c_t`` [intervened steps per step, a rate in [0, 1]];
  ``intervention:0.10`` is a budget of 10 % of each episode's steps. (``agents.evaluate`` pools steps over
  episodes instead; the two agree when the episodes are equally long.)
* ``correction``: ``c_t = info["filter_correction"] = ‖u_exec − u_prop‖`` [physical action units, (m/s, rad/s)].
  ``J_c`` is the mean over episodes of ``(1/T) Σ_t c_t`` [the episode's mean correction per step].

The reward the learner sees (:class:`LagrangianVecEnv`) is ``(r_t − λ·c_t) / (1 + λ)`` (``scale=True``, the
default): OmniSafe's PPO-Lag and Stooke et al. divide the combined advantage by ``1 + λ`` so that its size stays
bounded as λ grows — with no bound the value targets and, for SAC, the balance against the entropy bonus would
change scale with λ; at λ = 0 it is ``r_t`` exactly. ``scale=False`` gives the textbook ``r_t − λ·c_t``. Monitor
and ``episodes.csv`` keep recording the env's reward (this wrapper sits outside them): the task return and the
cost are reported apart, as the safe-RL tables do.

λ is updated by **projected dual ascent** on the rollouts' mean episode cost, ``λ ← max(0, λ + η·(Ĵ_c − d))``
(:class:`LagrangianCallback`; η is ``--lagrangian-lr``, units [λ per unit of cost excess, per update]), i.e. the
integral term of Stooke, Achiam & Abbeel's PID Lagrangian (ICML 2020) alone. Why dual ascent: it is the
published baseline every reader compares against, it has one gain where PID has three, and this machine cannot
afford a gain sweep. The proportional and derivative terms (which damp the overshoot and oscillation of plain
dual ascent) are there from Python (``kp``, ``kd``): ``λ = max(0, kp·e + I + kd·max(0, Ĵ_c − Ĵ_c,prev))`` with
``I ← max(0, I + η·e)``, ``e = Ĵ_c − d``.

λ is updated at the end of a rollout once ``update_every`` env steps have passed since the last update (PPO: every
rollout, ``n_steps·n_envs`` steps; SAC/TD3, whose rollouts are ``train_freq`` steps: every 4096 steps), from the
episodes that ended since, and not at all while none has. Off-policy caveat: the replay buffer keeps each
transition's reward shaped with the λ of the step it was collected at, as a penalty-in-the-reward SAC-Lag does;
OmniSafe's SAC-Lag learns a separate cost critic instead. An infinite limit never updates λ (it stays 0), so the
run is the plain algorithm step for step.

**Warm-up** (``warmup``, ``--lagrangian-warmup STEPS``): before ``STEPS`` env steps λ stays at 0 (the learner sees
the plain reward) and the updates only record the cost; dual ascent starts from λ = 0 at the first update at or past
``STEPS``. Why: a learner that meets the multiplier before it has learned the task can satisfy an intervention
budget by not moving — SAC at ``intervention:0.07`` did on one seed in three, its λ at 0.33 after 28k steps while it
still failed most episodes; delaying the multiplier lets it first learn to reach the goal (the same idea as
``--penalty-ramp`` for a fixed penalty).

Logged to the SB3 logger (stdout, CSV, TensorBoard): ``lagrangian/lambda``, ``lagrangian/episode_cost``,
``lagrangian/limit``, ``lagrangian/episodes``; one row per update in ``<out>/lagrangian.csv``
(:data:`HISTORY_FIELDS`) and the final λ in ``summary.json``.

Example:
    >>> c = parse_constraint("intervention:0.10")
    >>> c.signal, c.limit, c.label
    ('intervention', 0.1, 'constraint(intervention<=0.10)')
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

__all__ = ["DEFAULT_LR", "HISTORY_FIELDS", "SIGNALS", "Constraint", "LagrangianCallback", "LagrangianVecEnv",
           "check_lagrangian_lr", "check_lagrangian_warmup", "constraint_label", "parse_constraint", "step_cost"]

SIGNALS = ("collision", "intervention", "correction")
FILTER_SIGNALS = ("intervention", "correction")  # need the safety filter
PER_STEP = ("intervention", "correction")  # J_c averages over the episode's steps; collision sums
DEFAULT_LR = 0.1  # [λ per unit of cost excess, per update]
OFF_POLICY_UPDATE_EVERY = 4096  # [env steps] between λ updates for SAC/TD3
HISTORY_FIELDS = ("timesteps", "lambda", "episode_cost", "episodes", "limit")


@dataclass(frozen=True)
class Constraint:
    """A parsed ``--constraint SIGNAL:D``.

    Attributes:
        signal: One of :data:`SIGNALS`.
        limit: ``d`` in the signal's units (module docstring); ``inf``: never binding.
        text: ``d`` as written (kept for the label, e.g. ``0.10``).
    """

    signal: str
    limit: float
    text: str

    @property
    def spec(self) -> str:
        """``SIGNAL:D`` as written, the form stored in ``config.yaml``."""
        return f"{self.signal}:{self.text}"

    @property
    def label(self) -> str:
        """The results-table label, e.g. ``constraint(intervention<=0.10)``."""
        return constraint_label(self.signal, self.text)

    @property
    def needs_filter(self) -> bool:
        """Intervention and correction costs come from the safety filter."""
        return self.signal in FILTER_SIGNALS


def constraint_label(signal: str, limit: str, lr: float | None = None, warmup: int | None = None) -> str:
    """The results-table label of a constraint: ``constraint(SIGNAL<=D)``, with a non-default step and warm-up named.

    ``lr`` is named when it differs from :data:`DEFAULT_LR` and ``warmup`` when it is non-zero, so runs with the
    defaults keep the label they had before either was recorded.

    Example:
        >>> constraint_label("intervention", "0.07", lr=0.5, warmup=75000)
        'constraint(intervention<=0.07,lr=0.5,warmup=75000)'
    """
    extra = f",lr={float(lr):g}" if lr is not None and float(lr) != DEFAULT_LR else ""
    if warmup:
        extra += f",warmup={int(warmup)}"
    return f"constraint({signal}<={limit}{extra})"


def parse_constraint(spec: str, flag: str = "--constraint") -> Constraint:
    """Read ``SIGNAL:D`` (``collision:0.01``, ``intervention:0.10``, ``correction:0.05``, ``...:inf``).

    Raises:
        ValueError: Naming ``flag``, for a missing ``:``, an unknown signal, or ``D`` that is not a number ≥ 0.

    Example:
        >>> parse_constraint("collision:inf").limit
        inf
    """
    signal, sep, text = str(spec).partition(":")
    signal, text = signal.strip().lower(), text.strip()
    usage = f"{flag} takes SIGNAL:D with SIGNAL one of {', '.join(SIGNALS)} and a limit D >= 0"
    if not sep:
        raise ValueError(f"{usage}; got {spec!r} (no ':D')")
    if signal not in SIGNALS:
        raise ValueError(f"{usage}; got unknown signal {signal!r} in {spec!r}")
    try:
        limit = float(text)
    except ValueError:
        raise ValueError(f"{usage}; got limit {text!r} in {spec!r}, not a number") from None
    if not limit >= 0:  # also rejects NaN
        raise ValueError(f"{usage}; got limit {text!r} in {spec!r}")
    if signal == "intervention" and 1.0 < limit < math.inf:
        raise ValueError(f"{flag} intervention:D is a rate of intervened steps in [0, 1]; got {text!r}")
    return Constraint(signal, limit, text)


def check_lagrangian_lr(lr: float | None, constraint: str | None) -> None:
    """``ValueError`` naming ``--lagrangian-lr`` unless it is ``None`` or > 0, and given with ``--constraint``."""
    if lr is None:
        return
    if constraint is None:
        raise ValueError("--lagrangian-lr needs --constraint")
    if not (lr > 0 and math.isfinite(lr)):
        raise ValueError(f"--lagrangian-lr must be a finite number > 0, got {lr}")


def check_lagrangian_warmup(warmup: Any, flag: str = "--lagrangian-warmup") -> None:
    """``ValueError`` (``TypeError`` for a non-integer) naming ``flag`` unless ``warmup`` is an integer >= 0 [steps]."""
    if isinstance(warmup, bool) or not isinstance(warmup, (int, np.integer)):
        raise TypeError(f"{flag} must be an integer number of env steps, got {warmup!r}")
    if warmup < 0:
        raise ValueError(f"{flag} must be >= 0 [env steps], got {warmup}")


def step_cost(signal: str, info: dict[str, Any]) -> float:
    """The per-step cost ``c_t`` of ``signal`` from one step's info (units: module docstring)."""
    if signal == "collision":
        return float(info.get("cost", 0.0))
    if signal == "intervention":
        return float(bool(info.get("filter_intervened", False)))
    if signal == "correction":
        return float(info.get("filter_correction", 0.0))
    raise ValueError(f"unknown cost signal {signal!r}; one of {SIGNALS}")


class LagrangianVecEnv(VecEnvWrapper):
    """Shape every env's reward to ``(r − λ·c) / (1 + λ)`` and collect per-episode costs.

    Wraps the training ``VecEnv`` (``make_vec_env``'s DummyVecEnv/SubprocVecEnv, or the native vector path's
    VecMonitor), so λ lives in this process and no ``env_method`` round trip is needed. Adds
    ``info["lagrangian_cost"]`` (``c_t``) every step and ``info["episode_lagrangian_cost"]`` (the episode's
    ``J_c`` term) on an episode's last step.

    Args:
        venv: The training vector env.
        signal: One of :data:`SIGNALS`.
        scale: Divide by ``1 + λ`` (module docstring).
    """

    def __init__(self, venv: VecEnv, signal: str, scale: bool = True) -> None:
        if signal not in SIGNALS:
            raise ValueError(f"unknown cost signal {signal!r}; one of {SIGNALS}")
        super().__init__(venv)
        self.signal = signal
        self.scale = bool(scale)
        self.lam = 0.0
        self._sum = np.zeros(self.num_envs)
        self._len = np.zeros(self.num_envs, dtype=np.int64)
        self._finished: list[float] = []

    def reset(self) -> Any:
        """Reset the envs and the running episode sums."""
        self._sum[:] = 0.0
        self._len[:] = 0
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        """Step, shape the rewards with the current λ, and close finished episodes' costs."""
        obs, rewards, dones, infos = self.venv.step_wait()
        costs = np.array([step_cost(self.signal, info) for info in infos])
        self._sum += costs
        self._len += 1
        for i, info in enumerate(infos):
            info["lagrangian_cost"] = float(costs[i])
            if dones[i]:
                total = float(self._sum[i])
                value = total / max(int(self._len[i]), 1) if self.signal in PER_STEP else total
                info["episode_lagrangian_cost"] = value
                self._finished.append(value)
                self._sum[i], self._len[i] = 0.0, 0
        if self.lam:
            shaped = rewards.astype(np.float64) - self.lam * costs
            if self.scale:
                shaped /= 1.0 + self.lam
            rewards = shaped.astype(rewards.dtype)
        return obs, rewards, dones, infos

    def pop_episode_costs(self) -> list[float]:
        """The ``J_c`` terms of the episodes finished since the last call (and forget them)."""
        out, self._finished = self._finished, []
        return out


class LagrangianCallback(BaseCallback):
    """Update λ of a :class:`LagrangianVecEnv` by (PID-)projected dual ascent on the mean episode cost.

    Args:
        env: The wrapper whose ``lam`` is updated.
        limit: ``d`` [the signal's units]; ``inf``: λ stays 0.
        lr: η, the integral gain [λ per unit of cost excess, per update].
        kp: Proportional gain (0: plain dual ascent).
        kd: Derivative gain on cost increases (0: plain dual ascent).
        warmup: Env steps before the first λ update (λ stays 0 until then; the cost is still recorded).
        update_every: Env steps between updates (``None``: the rollout size for on-policy algorithms,
            :data:`OFF_POLICY_UPDATE_EVERY` for off-policy ones).
        history_csv: Where to write one row per update at the end of training (``None``: keep in memory).
        verbose: SB3 verbosity.
    """

    def __init__(self, env: LagrangianVecEnv, limit: float, lr: float = DEFAULT_LR, kp: float = 0.0,
                 kd: float = 0.0, update_every: int | None = None, history_csv: str | Path | None = None,
                 verbose: int = 0, warmup: int = 0) -> None:
        super().__init__(verbose)
        if not limit >= 0:
            raise ValueError(f"limit must be >= 0, got {limit}")
        for name, value in (("lr", lr), ("kp", kp), ("kd", kd)):
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        check_lagrangian_warmup(warmup, "warmup")
        self.warmup = int(warmup)
        self.env = env
        self.limit, self.lr, self.kp, self.kd = float(limit), float(lr), float(kp), float(kd)
        self.update_every = update_every
        self.history_csv = Path(history_csv) if history_csv is not None else None
        self.integral = 0.0
        self.previous_cost: float | None = None
        self.history: list[dict[str, float]] = []
        self._last_update = 0
        self._pending: list[float] = []

    @property
    def lam(self) -> float:
        """The current multiplier λ ≥ 0."""
        return self.env.lam

    def _init_callback(self) -> None:
        if self.update_every is None:
            from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

            # SB3's SAC/TD3 carry an ``n_steps`` too (1, the n-step return), so the type decides, not the attribute
            n_steps = None if isinstance(self.model, OffPolicyAlgorithm) else getattr(self.model, "n_steps", None)
            self.update_every = (int(n_steps) * self.env.num_envs if n_steps is not None
                                 else OFF_POLICY_UPDATE_EVERY)

    def update(self, episode_costs: Sequence[float]) -> float:
        """One update from these episodes' ``J_c`` terms; returns the new λ (unchanged without episodes)."""
        if not episode_costs or math.isinf(self.limit):
            return self.env.lam
        cost = float(np.mean(episode_costs))
        error = cost - self.limit
        self.integral = max(0.0, self.integral + self.lr * error)
        derivative = 0.0 if self.previous_cost is None else max(0.0, cost - self.previous_cost)
        self.previous_cost = cost
        self.env.lam = max(0.0, self.kp * error + self.integral + self.kd * derivative)
        return self.env.lam

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self._pending += self.env.pop_episode_costs()
        steps = int(self.model.num_timesteps)
        if steps - self._last_update >= int(self.update_every or 1) and self._pending:
            episodes, self._pending = self._pending, []
            self._last_update = steps
            if steps >= self.warmup:
                self.update(episodes)
            row = {"timesteps": float(steps), "lambda": self.env.lam, "episode_cost": float(np.mean(episodes)),
                   "episodes": float(len(episodes)), "limit": self.limit}
            self.history.append(row)
            self.logger.record("lagrangian/episode_cost", row["episode_cost"])
            self.logger.record("lagrangian/episodes", row["episodes"])
        self.logger.record("lagrangian/lambda", self.env.lam)
        self.logger.record("lagrangian/limit", self.limit)

    def _on_training_end(self) -> None:
        if self.history_csv is None:
            return
        self.history_csv.parent.mkdir(parents=True, exist_ok=True)
        with self.history_csv.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(HISTORY_FIELDS))
            writer.writeheader()
            writer.writerows(self.history)

    def totals(self) -> dict[str, Any]:
        """The run's Lagrangian figures for ``summary.json``."""
        last = self.history[-1] if self.history else {}
        return {"lagrangian_lambda_final": self.env.lam, "lagrangian_updates": len(self.history),
                "lagrangian_episode_cost_last": last.get("episode_cost"),
                "lagrangian_lambda_max": max((r["lambda"] for r in self.history), default=0.0)}
