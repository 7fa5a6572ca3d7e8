"""Evaluate a policy with or without the safety filter and report safety and intervention figures.

Usage::

    python -m agents.evaluate --env cbf_gym/UnicycleNav-v0 --policy clf|clf-paper|random|zero|PATH.zip \
        --episodes 100 --filter on|off --seed 0 [--env-kwargs level=2 max_speed=0.25] [--observe-filter] \
        [--residual clf [--residual-scale 0.5]] [--horizon T] [--json out.json] [--csv out.csv] [--plot DIR]

``--horizon T`` passes ``horizon=T`` [s] to the filter as ``agents.train`` does (0: the paper's one-step filter;
default: the filter's own default horizon layer). ``--policy pretrained:NAME`` evaluates a shipped model
(:mod:`agents.pretrained`) on the env it was trained on: its residual controller and filter feedback are set
from its manifest (``--residual`` unless given), and a changed observation layout fails, saying to retrain.

A model trained with ``--observe-filter`` is recognised by its observation size and gets the filter feedback
entries automatically (constant "no filtering" entries with ``--filter off``).

Prints a table and writes the same figures as JSON (one object with the keys of :data:`METRICS` plus
``config``) and/or CSV (one row per episode). Episode ``i`` is reset with seed ``seed + i``, so two
policies evaluated with the same seed face the same scenes. ``--plot DIR`` writes the four intervention figures of
the evaluated episodes (:func:`cbf_gym.viz.save_intervention_figures`: ``intervention_map.png``,
``correction_histogram.png``, ``rate_by_clearance.png``, ``plan_kinds.png``); logging them reads the safety state
before each step and changes nothing that is measured.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import zipfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.factory import make_env, merge_level, parse_env_kwargs, validate_env_id
from agents.policies import CLFPolicy, NavigationPolicy, RandomPolicy, ZeroPolicy
from agents.residual import residual_kwargs
from cbf_gym.viz import InterventionLog, save_intervention_figures
from cbf_gym.wrappers.feedback import FEEDBACK_SIZE
from cbf_gym.wrappers.safety_filter import SafetyFilter

__all__ = ["METRICS", "EpisodeRecord", "evaluate", "load_policy", "main", "summarise"]

METRICS = (
    "success_rate",
    "collision_rate",
    "cost_per_episode",
    "intervention_rate",
    "mean_correction",
    "infeasible_steps",
    "mean_time_to_goal",
    "min_clearance",
    "solve_time_median_us",
    "solve_time_p99_us",
)
ALGOS = ("ppo", "sac", "td3")


@dataclass(frozen=True)
class EpisodeRecord:
    """Figures of one evaluation episode.

    Attributes:
        seed: Reset seed.
        steps: Steps taken.
        ret: Undiscounted return.
        success: Reached the goal.
        collision: Any step with a collision.
        cost: Sum of ``info["cost"]``.
        interventions: Steps the filter changed the action (0 without filter).
        infeasible: Steps whose QP failed (0 without filter).
        correction_sum: Sum of the filter's corrections.
        min_clearance: Smallest ``info["min_clearance"]`` [m].
        time_to_goal: Time of arrival [s] (NaN if not reached).
        collided_after_infeasible: A collision happened and some QP before it failed.
    """

    seed: int
    steps: int
    ret: float
    success: bool
    collision: bool
    cost: float
    interventions: int
    infeasible: int
    correction_sum: float
    min_clearance: float
    time_to_goal: float
    collided_after_infeasible: bool


def _find_filter(env: gym.Env[Any, Any]) -> SafetyFilter | None:
    while isinstance(env, gym.Wrapper):
        if isinstance(env, SafetyFilter):
            return env
        env = env.env
    return None


def evaluate(
    env: gym.Env[Any, Any],
    policy: Any,
    episodes: int,
    seed: int = 0,
    deterministic: bool = True,
    progress: bool = True,
    log: InterventionLog | None = None,
) -> list[EpisodeRecord]:
    """Roll ``policy`` out for ``episodes`` episodes (episode ``i`` reset with seed ``seed + i``).

    Args:
        env: A single env (wrapped or not).
        policy: Anything with SB3's ``predict(obs, state, episode_start, deterministic)``.
        episodes: Number of episodes, >= 1.
        seed: Seed of the first episode.
        deterministic: Passed to ``predict``.
        progress: Show a tqdm progress bar.
        log: If given, every step is added to it (:meth:`~cbf_gym.viz.InterventionLog.add`, episode ``i`` as
            episode ``i``), for the intervention figures.

    Returns:
        One :class:`EpisodeRecord` per episode.
    """
    from tqdm.auto import tqdm

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    dt = float(env.unwrapped.params.sim.dt) if hasattr(env.unwrapped, "params") else float("nan")
    records = []
    for i in tqdm(range(episodes), desc="evaluate", disable=not progress, unit="ep"):
        obs, _ = env.reset(seed=seed + i)
        done = False
        steps, ret, cost, inter, infeas, corr = 0, 0.0, 0.0, 0, 0, 0.0
        collision = success = after_infeasible = False
        min_clear = math.inf
        while not done:
            action, _ = policy.predict(obs, deterministic=deterministic)
            state = env.unwrapped.safety_state() if log is not None else None  # read-only: changes nothing
            obs, reward, terminated, truncated, info = env.step(action)
            if log is not None and state is not None:
                log.add(state, info, episode=i)
            done = terminated or truncated
            steps += 1
            ret += float(reward)
            cost += float(info.get("cost", 0.0))
            inter += int(info.get("filter_intervened", False))
            infeas += int(not info.get("filter_feasible", True))
            corr += float(info.get("filter_correction", 0.0))
            min_clear = min(min_clear, float(info.get("min_clearance", math.inf)))
            if info.get("collision", False):
                after_infeasible = after_infeasible or (not collision and infeas > 0)
                collision = True
            success = success or bool(info.get("is_success", False))
        records.append(EpisodeRecord(
            seed=seed + i, steps=steps, ret=ret, success=success, collision=collision, cost=cost,
            interventions=inter, infeasible=infeas, correction_sum=corr, min_clearance=min_clear,
            time_to_goal=steps * dt if success else float("nan"), collided_after_infeasible=after_infeasible,
        ))
    return records


def _number(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def summarise(records: Sequence[EpisodeRecord], solve_stats: dict[str, float] | None = None) -> dict[str, Any]:
    """Aggregate episode records into the :data:`METRICS` (``None`` where undefined, e.g. no success)."""
    n = len(records)
    steps = sum(r.steps for r in records)
    ttg = [r.time_to_goal for r in records if r.success]
    stats = solve_stats or {}
    return {
        "episodes": n,
        "success_rate": sum(r.success for r in records) / n,
        "collision_rate": sum(r.collision for r in records) / n,
        "cost_per_episode": sum(r.cost for r in records) / n,
        "intervention_rate": sum(r.interventions for r in records) / max(steps, 1),
        "mean_correction": sum(r.correction_sum for r in records) / max(steps, 1),
        "infeasible_steps": sum(r.infeasible for r in records),
        "mean_time_to_goal": _number(float(np.mean(ttg))) if ttg else None,
        "min_clearance": _number(min(r.min_clearance for r in records)),
        "solve_time_median_us": _number(stats.get("median_us", float("nan"))),
        "solve_time_p99_us": _number(stats.get("p99_us", float("nan"))),
        "collisions_after_infeasible": sum(r.collided_after_infeasible for r in records),
        "mean_return": sum(r.ret for r in records) / n,
    }


def _algo_of(path: Path) -> str:
    """The SB3 algorithm that saved ``path`` (read from the zip's ``data`` entry)."""
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise ValueError(f"--policy {path}: not a Stable-Baselines3 model zip ({exc})") from exc
    module = str(data.get("policy_class", {}).get("__module__", ""))
    for algo in ALGOS:
        if f".{algo}." in module or module.endswith(f".{algo}"):
            return algo
    if "common.policies" in module:  # PPO/A2C share ActorCriticPolicy
        return "ppo"
    raise ValueError(f"--policy {path}: cannot tell the algorithm from policy module {module!r}")


def load_policy(spec: str, env: gym.Env[Any, Any], seed: int = 0) -> Any:
    """The policy named by ``spec``: ``clf``, ``clf-paper``, ``random``, ``zero`` or a saved SB3 model's path.

    ``clf`` is the goal-reaching :class:`NavigationPolicy`; ``clf-paper`` the paper's quadratic-CLF :class:`CLFPolicy`;
    ``pretrained:NAME`` a shipped model (:func:`agents.pretrained.load`).
    """
    if spec.startswith("pretrained:"):
        from agents import pretrained

        return pretrained.load(spec[len("pretrained:"):])
    if spec == "clf":
        return NavigationPolicy(env)
    if spec == "clf-paper":
        return CLFPolicy(env)
    if spec == "random":
        return RandomPolicy(env.action_space, seed=seed)
    if spec == "zero":
        return ZeroPolicy(env.action_space)
    path = Path(spec)
    if not path.is_file():
        raise ValueError(f"--policy must be clf, clf-paper, random, zero or a model .zip; {spec!r} is none of these")
    import stable_baselines3 as sb3

    algo = _algo_of(path)
    return getattr(sb3, algo.upper()).load(path, device="cpu")


def _wants_feedback(policy: Any, env: gym.Env[Any, Any]) -> bool:
    """An SB3 model whose observations are the env's plus the filter feedback entries."""
    space = getattr(policy, "observation_space", None)
    shape = getattr(space, "shape", None)
    base = env.observation_space.shape
    return bool(shape and base and len(shape) == 1 and shape[0] == base[0] + FEEDBACK_SIZE)


def check_observation_size(policy: Any, env: gym.Env[Any, Any]) -> None:
    """``ValueError`` when an SB3 model expects another observation size than ``env`` gives (say which flag)."""
    space = getattr(policy, "observation_space", None)
    want, have = getattr(space, "shape", None), env.observation_space.shape
    if want is None or want == have:
        return
    gap = want[0] - have[0] if len(want) == len(have) == 1 else None
    hint = (" (a model trained with --residual needs --residual here)" if gap in (2, 2 + FEEDBACK_SIZE)
            else " (was it trained without --residual? then drop it)" if gap in (-2, FEEDBACK_SIZE - 2) else "")
    raise ValueError(f"the model expects observations of shape {want}, the env gives {have}{hint}")


def format_table(summary: dict[str, Any]) -> str:
    """A two-column text table of the metrics."""
    lines = [f"{'metric':<26} value", "-" * 40]
    for key in ("episodes", *METRICS, "collisions_after_infeasible", "mean_return"):
        v = summary[key]
        lines.append(f"{key:<26} {'n/a' if v is None else (f'{v:.4g}' if isinstance(v, float) else v)}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m agents.evaluate", description=__doc__.splitlines()[0])
    parser.add_argument("--env", required=True, help="registered env id, e.g. cbf_gym/UnicycleNav-v0")
    parser.add_argument("--policy", required=True,
                        help="clf | clf-paper | random | zero | PATH.zip (SB3 model) | pretrained:NAME")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--filter", choices=("on", "off"), default="on")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--env-kwargs", nargs="+", default=[], metavar="KEY=VALUE",
                        help="gym.make keyword arguments, values read as YAML (RL Zoo's flag), e.g. level=2")
    parser.add_argument("--level", type=int, default=None, help="alias of --env-kwargs level=N")
    parser.add_argument("--observe-filter", action="store_true",
                        help="append the filter feedback to the observation (auto-detected for SB3 models)")
    parser.add_argument("--residual", choices=("clf", "clf-paper"), default=None,
                        help="the policy is a residual on this controller (a model trained with --residual)")
    parser.add_argument("--residual-scale", type=float, default=None, help="its scale, as in training")
    parser.add_argument("--horizon", type=float, default=None,
                        help="filter horizon T [s] (0: one-step filter; default: the filter's default)")
    parser.add_argument("--backend", choices=("daqp", "osqp"), default=None, help="filter QP back end")
    parser.add_argument("--on-infeasible", choices=("fallback", "brake", "raise"), default="fallback")
    parser.add_argument("--json", type=Path, default=None, help="write the summary as JSON")
    parser.add_argument("--csv", type=Path, default=None, help="write per-episode rows as CSV")
    parser.add_argument("--plot", type=Path, default=None, metavar="DIR",
                        help="write the four intervention figures (PNG) of the evaluated episodes into DIR")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        validate_env_id(args.env)
        env_kwargs = merge_level(parse_env_kwargs(args.env_kwargs), args.level)
        filter_kwargs: dict[str, Any] = {"backend": args.backend, "on_infeasible": args.on_infeasible}
        if args.horizon is not None:
            if not args.horizon >= 0:
                raise ValueError(f"--horizon must be >= 0 [s] (0: the one-step filter), got {args.horizon}")
            if args.filter == "off":
                raise ValueError("--horizon needs the filter (--filter on)")
            filter_kwargs["horizon"] = args.horizon
        shipped = args.policy[len("pretrained:"):] if args.policy.startswith("pretrained:") else None
        if shipped is not None and args.residual is None:
            from agents import pretrained

            residual = pretrained.env_args(shipped)["residual"]
        else:
            residual = residual_kwargs({"residual": args.residual, "residual_scale": args.residual_scale})
        env_args = {"filtered": args.filter == "on", "filter_kwargs": filter_kwargs, "env_kwargs": env_kwargs,
                    "residual": residual}
        observe = args.observe_filter
        env = make_env(args.env, feedback_kwargs={"observe_filter": observe}, **env_args)
        policy = load_policy(args.policy, env, seed=args.seed)
        if not observe and _wants_feedback(policy, env):
            observe = True
            env.close()
            env = make_env(args.env, feedback_kwargs={"observe_filter": True}, **env_args)
        if shipped is not None:
            from agents import pretrained

            pretrained.check_env(shipped, env)
        check_observation_size(policy, env)
    except (ValueError, TypeError) as exc:
        parser.exit(2, f"error: {exc}\n")
    log = InterventionLog() if args.plot else None
    records = evaluate(env, policy, args.episodes, seed=args.seed, progress=not args.no_progress, log=log)
    filt = _find_filter(env)
    summary = summarise(records, filt.solve_stats.as_dict() if filt else None)
    summary["config"] = {
        "env": args.env, "policy": args.policy, "episodes": args.episodes, "filter": args.filter,
        "seed": args.seed, "env_kwargs": env_kwargs, "observe_filter": observe,
        "backend": filt.params.solver.backend if filt else None,
        "on_infeasible": args.on_infeasible if filt else None, "residual": residual,
        "margin_m": filt.margin if filt else None, "horizon_s": filt.horizon if filt else None,
        "sampled_data": filt.sampled_data if filt else None,
    }
    print(format_table(summary))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    if args.csv:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        with args.csv.open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(asdict(records[0])))
            writer.writeheader()
            writer.writerows(asdict(r) for r in records)
    if log is not None:
        for path in save_intervention_figures(log.records, args.plot).values():
            print(f"wrote {path}")
    env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
