"""Stable-Baselines3 callbacks that log what the safety filter did while an agent learns.

* :class:`SafetyMetricsCallback` — counts collisions, costs, interventions and infeasible QPs on every
  training step, logs them (``safety/*``) to every configured SB3 output (stdout, CSV, TensorBoard) and
  keeps per-episode rows for the learning curves (written to ``<out>/episodes.csv``).
* :class:`SeededEvalCallback` — evaluates the current policy every ``eval_freq`` steps on a fixed list
  of seeds through :func:`agents.evaluate.evaluate`, logs ``eval/*`` and keeps the best model.
* :class:`PenaltyRampCallback` — a warm-up schedule for the filter's penalties: none at first, then a linear
  ramp to their full weight, set on every training env through ``env_method``.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["EPISODE_FIELDS", "PenaltyRampCallback", "SafetyMetricsCallback", "SeededEvalCallback", "ramp_scale"]

EPISODE_FIELDS = (
    "timesteps", "episode", "return", "length", "success", "cost", "collisions",
    "interventions", "intervention_rate", "mean_correction", "infeasible",
)


class SafetyMetricsCallback(BaseCallback):
    """Count safety events during training and log them.

    Args:
        out_csv: Where to write one row per finished episode (``None``: keep in memory only).
        verbose: SB3 verbosity.
    """

    def __init__(self, out_csv: str | Path | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.out_csv = Path(out_csv) if out_csv is not None else None
        self.rows: list[dict[str, float]] = []
        self.collisions = 0
        self.collisions_feasible = 0
        self.infeasible_steps = 0
        self.interventions = 0
        self.steps = 0
        self._episode_infeasible: np.ndarray | None = None

    def _on_training_start(self) -> None:
        self._episode_infeasible = np.zeros(self.training_env.num_envs, dtype=np.int64)

    def _on_step(self) -> bool:
        infos: list[dict[str, Any]] = self.locals["infos"]
        assert self._episode_infeasible is not None
        for i, info in enumerate(infos):
            self.steps += 1
            infeasible = not info.get("filter_feasible", True)
            self.infeasible_steps += int(infeasible)
            self._episode_infeasible[i] += int(infeasible)
            self.interventions += int(info.get("filter_intervened", False))
            if info.get("collision", False):
                self.collisions += 1
                # The filter's claim: no collision in an episode whose QPs were all feasible.
                self.collisions_feasible += int(self._episode_infeasible[i] == 0)
            if "episode" in info:
                ep = info["episode"]
                length = float(ep["l"])
                self.rows.append({
                    "timesteps": float(self.num_timesteps),
                    "episode": float(len(self.rows)),
                    "return": float(ep["r"]),
                    "length": length,
                    "success": float(bool(info.get("is_success", False))),
                    "cost": float(info.get("episode_cost", 0.0)),
                    "collisions": float(info.get("episode_collisions", 0.0)),
                    "interventions": float(info.get("filter_episode_interventions", 0.0)),
                    "intervention_rate": float(info.get("filter_episode_intervention_rate", 0.0)),
                    "mean_correction": float(info.get("filter_episode_mean_correction", 0.0)),
                    "infeasible": float(info.get("filter_episode_infeasible", 0.0)),
                })
                self._episode_infeasible[i] = 0
        return True

    def _on_rollout_end(self) -> None:
        recent = self.rows[-20:]
        self.logger.record("safety/collisions_total", self.collisions)
        self.logger.record("safety/collisions_with_all_qps_feasible", self.collisions_feasible)
        self.logger.record("safety/infeasible_steps_total", self.infeasible_steps)
        self.logger.record("safety/intervention_rate_total", self.interventions / max(self.steps, 1))
        if recent:
            for key in ("success", "cost", "intervention_rate", "mean_correction", "infeasible"):
                self.logger.record(f"safety/ep_{key}_mean", float(np.mean([r[key] for r in recent])))

    def _on_training_end(self) -> None:
        if self.out_csv is None:
            return
        self.out_csv.parent.mkdir(parents=True, exist_ok=True)
        with self.out_csv.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(EPISODE_FIELDS))
            writer.writeheader()
            writer.writerows(self.rows)

    def totals(self) -> dict[str, float]:
        """Training-wide totals."""
        return {
            "train_steps": float(self.steps),
            "train_episodes": float(len(self.rows)),
            "train_collisions": float(self.collisions),
            "train_collisions_with_all_qps_feasible": float(self.collisions_feasible),
            "train_infeasible_steps": float(self.infeasible_steps),
            "train_intervention_rate": self.interventions / max(self.steps, 1),
        }


class SeededEvalCallback(BaseCallback):
    """Evaluate on a fixed list of seeds every ``eval_freq`` calls and keep the best model.

    Args:
        eval_env: A single (non-vectorised) env, built like the training env.
        seeds: The first seed; episodes use ``seed, seed + 1, ...``.
        n_episodes: Episodes per evaluation.
        eval_freq: Evaluate every this many callback calls (per env step of the vec env).
        best_model_path: Where to save the model with the best success rate, then return.
        verbose: SB3 verbosity.
    """

    def __init__(
        self,
        eval_env: gym.Env[Any, Any],
        seeds: int,
        n_episodes: int,
        eval_freq: int,
        best_model_path: str | Path | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.eval_env = eval_env
        self.seed = int(seeds)
        self.n_episodes = int(n_episodes)
        self.eval_freq = int(eval_freq)
        self.best_model_path = Path(best_model_path) if best_model_path else None
        self.best: tuple[float, float] = (-np.inf, -np.inf)
        self.history: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
            self.run_evaluation()
        return True

    def run_evaluation(self) -> dict[str, Any]:
        """Evaluate now, log ``eval/*`` and return the summary."""
        from agents.evaluate import evaluate, summarise

        records = evaluate(self.eval_env, self.model, self.n_episodes, seed=self.seed, progress=False)
        summary = summarise(records)
        for key in ("success_rate", "collision_rate", "cost_per_episode", "intervention_rate", "mean_return"):
            self.logger.record(f"eval/{key}", summary[key])
        self.history.append({"timesteps": float(self.num_timesteps), **{
            k: float(summary[k]) for k in ("success_rate", "collision_rate", "intervention_rate", "mean_return")}})
        score = (summary["success_rate"] - summary["collision_rate"], summary["mean_return"])
        if score > self.best and self.best_model_path is not None:
            self.best = score
            self.model.save(self.best_model_path)
        return summary


def ramp_scale(progress: float, start: float, end: float) -> float:
    """The warm-up factor in [0, 1] at training ``progress`` (fraction of the budget done).

    0 before ``start``, 1 from ``end`` on, linear in between (a step at ``start`` when ``start == end``).

    Example:
        >>> [round(ramp_scale(p, 0.2, 0.6), 6) for p in (0.0, 0.2, 0.4, 0.6, 1.0)]
        [0.0, 0.0, 0.5, 1.0, 1.0]
    """
    if progress >= end:
        return 1.0
    if progress <= start:
        return 0.0
    return (progress - start) / (end - start)


def check_ramp(start: float, end: float) -> None:
    """``ValueError`` naming ``--penalty-ramp`` unless 0 <= start <= end <= 1."""
    if not (0.0 <= start <= end <= 1.0):
        raise ValueError(f"--penalty-ramp START END needs 0 <= START <= END <= 1 (fractions of --timesteps), "
                         f"got {start} {end}")


class PenaltyRampCallback(BaseCallback):
    """Warm the filter's training penalties up: off until ``start``, linear to full weight at ``end``.

    Why: a penalty on the filter's corrections from the first step teaches a fresh policy to stand still (it
    cannot yet reach the goal, so avoiding the filter is all it can win); learning to reach first and to need
    the filter less afterwards keeps both. Each penalty is set on every training env by
    ``VecEnv.env_method("set_correction_penalty" | "set_intervention_penalty", weight)``, which reaches the
    outermost wrapper holding it (:class:`~cbf_gym.wrappers.feedback.FilterFeedback`,
    :class:`~cbf_gym.SafetyFilter`, or their vector forms), whenever the weight changes by more than 0.1 % of
    its full value; logged as ``train/correction_penalty`` and ``train/intervention_penalty``.

    Args:
        correction_penalty: Full k of the correction penalty (0: not scheduled).
        intervention_penalty: Full indicator penalty per intervened step (0: not scheduled).
        start: Fraction of the training budget before which both penalties are 0.
        end: Fraction from which both are at full weight.
        verbose: SB3 verbosity.

    Raises:
        ValueError: For negative penalties or not 0 <= start <= end <= 1.
    """

    def __init__(self, correction_penalty: float = 0.0, intervention_penalty: float = 0.0,
                 start: float = 0.25, end: float = 0.5, verbose: int = 0) -> None:
        super().__init__(verbose)
        check_ramp(start, end)
        for name, value in (("correction_penalty", correction_penalty),
                            ("intervention_penalty", intervention_penalty)):
            if not value >= 0:
                raise ValueError(f"{name} must be >= 0, got {value}")
        self.full = {"correction_penalty": float(correction_penalty),
                     "intervention_penalty": float(intervention_penalty)}
        self.start, self.end = float(start), float(end)
        self.current: dict[str, float] = {}
        self._budget = 1

    def _on_training_start(self) -> None:
        self._budget = max(int(getattr(self.model, "_total_timesteps", 0)) or 1, 1)
        self.current = {}
        self._apply()

    def _apply(self) -> None:
        scale = ramp_scale(self.num_timesteps / self._budget, self.start, self.end)
        for name, full in self.full.items():
            if not full:
                continue
            value = full * scale
            if name in self.current and abs(value - self.current[name]) <= 1e-3 * full:
                continue
            self.training_env.env_method(f"set_{name}", value)
            self.current[name] = value
        for name, value in self.current.items():
            self.logger.record(f"train/{name}", value)

    def _on_step(self) -> bool:
        self._apply()
        return True
