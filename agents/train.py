"""Train a Stable-Baselines3 agent with or without the safety filter.

Usage::

    python -m agents.train --algo ppo|sac|td3 --env cbf_gym/UnicycleNav-v0 --filter on|off \
        --timesteps 100000 --seed 0 --out runs/ppo_filter_s0 [--env-kwargs level=1 max_speed=0.25] \
        [--intervention-penalty 0.1] [--correction-penalty 0.1] [--observe-filter] [--store-executed] \
        [--horizon 3.0] [--penalty-ramp 0.25 0.5] [--n-envs 1] [--subproc | --vectorized] \
        [--set learning_rate=1e-4 --set n_steps=512] [--constraint intervention:0.10 [--lagrangian-lr 0.1]
        [--lagrangian-warmup 0]]

Training signals (all off by default): ``--intervention-penalty p`` subtracts p on every intervened step (the
filter's indicator penalty); ``--correction-penalty k`` subtracts k·‖u_exec − u_prop‖ (physical units);
``--observe-filter`` appends the previous step's filtering to the observation; ``--store-executed`` (SAC/TD3)
stores the executed action in the replay buffer (:class:`agents.buffers.ExecutedActionReplayBuffer`).
``--horizon T`` passes ``horizon=T`` [s] to the filter (its horizon layer; 0: the one-step filter; default: the
filter's own default). ``--penalty-ramp START END`` warms the penalties up: 0 before START, linear to full weight
at END (fractions of ``--timesteps``), so the policy learns to reach the goal before it learns to avoid the filter.
``--residual clf`` learns a residual on the nominal NavigationPolicy (:mod:`agents.residual`); evaluate such a
model with ``agents.evaluate --residual clf``. ``--constraint SIGNAL:D`` (``collision``, ``intervention`` or
``correction``) learns a Lagrange multiplier for the per-episode cost limit D (:mod:`agents.lagrangian`, which
defines the units; ``--lagrangian-lr`` its dual-ascent step, ``--lagrangian-warmup`` the env steps before λ moves).

Writes into ``--out``: ``config.yaml`` (everything resolved), ``model.zip`` (final), ``best_model.zip``
(best on the fixed evaluation seeds), ``checkpoints/``, ``monitor/`` (SB3 Monitor CSVs with the
filter's episode keys), ``progress.csv`` and TensorBoard events (SB3 logger), ``episodes.csv`` (one
row per training episode: return, success, cost, collisions, intervention rate, ...), ``eval.csv`` and
``summary.json`` (training-wide collision and intervention totals plus the final evaluation) and, with
``--constraint``, ``lagrangian.csv`` (λ and the mean episode cost at every update).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from agents.factory import (
    MONITOR_KEYS,
    env_factory,
    make_env,
    merge_level,
    parse_env_kwargs,
    parse_value,
    validate_env_id,
    validate_filter_kwargs,
)

__all__ = ["ALGOS", "build_model", "check_options", "load_hyperparameters", "main", "train"]

ALGOS = ("ppo", "sac", "td3")
CONFIG_DIR = Path(__file__).parent / "configs"


def load_hyperparameters(algo: str, overrides: Sequence[str] = ()) -> dict[str, Any]:
    """The algorithm's YAML hyperparameters with ``key=value`` overrides (values parsed as YAML).

    Args:
        algo: ``ppo``, ``sac`` or ``td3``.
        overrides: ``key=value`` strings, e.g. ``learning_rate=1e-4``.

    Returns:
        The hyperparameter dict.
    """
    if algo not in ALGOS:
        raise ValueError(f"--algo must be one of {ALGOS}, got {algo!r}")
    hp: dict[str, Any] = yaml.safe_load((CONFIG_DIR / f"{algo}.yaml").read_text())
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects key=value, got {item!r}")
        hp[key.strip()] = parse_value(value)
    return hp


def _plain(value: Any) -> Any:
    """``value`` if YAML can write it, else its ``repr`` (e.g. a ``Params`` object)."""
    if isinstance(value, (bool, int, float, str, type(None))):
        return value
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    return repr(value)


def build_model(algo: str, env: Any, hp: dict[str, Any], seed: int) -> Any:
    """Instantiate the SB3 model for ``algo`` with hyperparameters ``hp``."""
    import numpy as np
    import stable_baselines3 as sb3
    from stable_baselines3.common.noise import NormalActionNoise

    hp = dict(hp)
    policy = hp.pop("policy", "MlpPolicy")
    noise_std = hp.pop("action_noise_std", None)
    if noise_std is not None and algo in ("td3", "sac"):
        n = env.action_space.shape[0]
        hp["action_noise"] = NormalActionNoise(np.zeros(n), float(noise_std) * np.ones(n))
    cls = getattr(sb3, algo.upper())
    return cls(policy, env, seed=seed, verbose=0, device="cpu", tensorboard_log=None, **hp)


def check_options(
    algo: str,
    filtered: bool,
    timesteps: int,
    n_envs: int = 1,
    intervention_penalty: float = 0.0,
    correction_penalty: float = 0.0,
    observe_filter: bool = False,
    store_executed: bool = False,
    horizon: float | None = None,
    penalty_ramp: Sequence[float] | None = None,
    constraint: str | None = None,
    lagrangian_lr: float | None = None,
    lagrangian_warmup: int | None = None,
) -> None:
    """Raise ``ValueError`` naming the flag for options :func:`train` rejects (cheap: builds nothing)."""
    if algo not in ALGOS:
        raise ValueError(f"--algo must be one of {ALGOS}, got {algo!r}")
    if timesteps <= 0:
        raise ValueError(f"--timesteps must be > 0, got {timesteps}")
    if n_envs < 1:
        raise ValueError(f"--n-envs must be >= 1, got {n_envs}")
    for name, value in (("--intervention-penalty", intervention_penalty),
                        ("--correction-penalty", correction_penalty)):
        if not value >= 0:
            raise ValueError(f"{name} must be >= 0, got {value}")
    options = {"--intervention-penalty": intervention_penalty, "--correction-penalty": correction_penalty,
               "--observe-filter": observe_filter, "--store-executed": store_executed, "--horizon": horizon}
    used = [k for k, v in options.items() if v and not (k == "--horizon" and v is None)]
    if used and not filtered:
        raise ValueError(f"{', '.join(used)} need the filter (--filter on)")
    if store_executed and algo not in ("sac", "td3"):
        raise ValueError(f"--store-executed is for the off-policy algorithms (sac, td3), not {algo}")
    if horizon is not None and not horizon >= 0:
        raise ValueError(f"--horizon must be >= 0 [s] (0: the one-step filter), got {horizon}")
    if penalty_ramp is not None:
        from agents.callbacks import check_ramp

        if len(penalty_ramp) != 2:
            raise ValueError(f"--penalty-ramp takes START END, got {list(penalty_ramp)}")
        check_ramp(*(float(v) for v in penalty_ramp))
        if not (intervention_penalty or correction_penalty):
            raise ValueError("--penalty-ramp needs a penalty to ramp (--correction-penalty or --intervention-penalty)")
    if constraint is not None or lagrangian_lr is not None:
        from agents.lagrangian import check_lagrangian_lr, parse_constraint

        check_lagrangian_lr(lagrangian_lr, constraint)
        if constraint is not None and parse_constraint(constraint).needs_filter and not filtered:
            raise ValueError(f"--constraint {constraint} needs the filter (--filter on); without it use collision:D")
    if lagrangian_warmup is not None:
        from agents.lagrangian import check_lagrangian_warmup

        if constraint is None:
            raise ValueError("--lagrangian-warmup needs --constraint")
        check_lagrangian_warmup(lagrangian_warmup)


def _vector_env(env_id: str, n_envs: int, seed: int, filtered: bool, filter_kwargs: dict[str, Any] | None,
                feedback_kwargs: dict[str, Any], env_kwargs: dict[str, Any] | None, out: Path) -> Any:
    """The batched training env: native vector env → VectorSafetyFilter → VectorFilterFeedback → SB3 adapter.

    ``episode_cost`` / ``episode_collisions`` (single-env :class:`agents.factory.EpisodeCost`) are not recorded in
    the monitor here; :class:`agents.callbacks.SafetyMetricsCallback` still counts every collision per step.
    """
    import gymnasium as gym
    from stable_baselines3.common.vec_env import VecMonitor

    from cbf_gym import VectorSafetyFilter
    from cbf_gym.sb3 import VecEnvAdapter
    from cbf_gym.wrappers.feedback import VectorFilterFeedback
    from cbf_gym.wrappers.safety_filter import EPISODE_KEYS

    envs = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point", **(env_kwargs or {}))
    keys: tuple[str, ...] = ("is_success",)
    if filtered:
        envs = VectorSafetyFilter(envs, **(filter_kwargs or {}))
        keys += EPISODE_KEYS
        fb = {k: v for k, v in feedback_kwargs.items() if v}
        if fb:
            envs = VectorFilterFeedback(envs, **fb)
    venv = VecEnvAdapter(envs)
    venv.seed(seed)
    (out / "monitor").mkdir(parents=True, exist_ok=True)
    return VecMonitor(venv, filename=str(out / "monitor" / "vector"), info_keywords=keys)


def train(
    algo: str,
    env_id: str,
    filtered: bool,
    timesteps: int,
    seed: int,
    out: Path,
    intervention_penalty: float = 0.0,
    n_envs: int = 1,
    subproc: bool = False,
    overrides: Sequence[str] = (),
    eval_freq: int = 10_000,
    eval_episodes: int = 20,
    eval_seed: int = 10_000,
    checkpoint_freq: int = 50_000,
    threads: int = 1,
    progress: bool = True,
    env_kwargs: dict[str, Any] | None = None,
    correction_penalty: float = 0.0,
    observe_filter: bool = False,
    store_executed: bool = False,
    horizon: float | None = None,
    vectorized: bool = False,
    penalty_ramp: Sequence[float] | None = None,
    residual: str | None = None,
    residual_scale: float | None = None,
    constraint: str | None = None,
    lagrangian_lr: float | None = None,
    lagrangian_warmup: int | None = None,
) -> dict[str, Any]:
    """Train one agent; see the module docstring for what lands in ``out``.

    Args:
        algo: ``ppo``, ``sac`` or ``td3``.
        env_id: A registered env id.
        filtered: Train through :class:`cbf_gym.SafetyFilter`.
        timesteps: Training steps (all envs together).
        seed: Seed of the model, the envs (env i: ``seed + i``) and torch.
        out: Output folder.
        intervention_penalty: The filter's indicator penalty per intervened step (filtered only).
        n_envs: Parallel training envs.
        subproc: ``SubprocVecEnv`` instead of ``DummyVecEnv``.
        overrides: ``key=value`` hyperparameter overrides.
        eval_freq: Evaluate every this many steps during training.
        eval_episodes: Episodes per evaluation (seeds ``eval_seed, eval_seed + 1, ...``).
        eval_seed: First evaluation seed.
        checkpoint_freq: Save a checkpoint every this many steps.
        threads: Torch threads.
        progress: Show SB3's progress bar.
        env_kwargs: Passed to ``gym.make``.
        correction_penalty: k of the correction penalty r − k·‖u_exec − u_prop‖ (filtered only).
        observe_filter: Append the filter's previous-step feedback to the observation (filtered only).
        store_executed: SAC/TD3: store the executed action in the replay buffer (filtered only).
        horizon: The filter's horizon T [s] (its ``horizon`` argument): 0 is the paper's one-step filter, ``None``
            the filter's default (``Params().horizon.horizon``).
        vectorized: Train on the native batched env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``
            with :class:`cbf_gym.VectorSafetyFilter`, through :class:`cbf_gym.sb3.VecEnvAdapter`) instead of
            ``n_envs`` single envs; ``subproc`` does not apply. Evaluation uses the single env either way.
        penalty_ramp: ``(start, end)`` fractions of ``timesteps``: both penalties are 0 before ``start`` and rise
            linearly to their full weight at ``end`` (:class:`agents.callbacks.PenaltyRampCallback`); ``None``: full
            weight from the first step.
        residual: Learn a residual on this nominal controller (``"clf"`` or ``"clf-paper"``,
            :class:`agents.residual.ResidualAction`) instead of the whole action; ``None``: off. Not with
            ``vectorized``.
        residual_scale: The residual's largest magnitude per component [normalised action units] (``None``:
            :data:`agents.residual.DEFAULT_SCALE`).
        constraint: ``SIGNAL:D``, a per-episode cost limit learned with a Lagrange multiplier
            (:mod:`agents.lagrangian`); ``None``: off.
        lagrangian_lr: The multiplier's dual-ascent step (``None``: :data:`agents.lagrangian.DEFAULT_LR`).
        lagrangian_warmup: Env steps with λ held at 0 before dual ascent starts (``None``: 0).

    Returns:
        The run summary (also written to ``out/summary.json``).

    Raises:
        ValueError: For a bad budget, penalty, a filter option without the filter, or an unknown algorithm.
    """
    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from agents.callbacks import PenaltyRampCallback, SafetyMetricsCallback, SeededEvalCallback
    from agents.evaluate import evaluate, summarise

    check_options(algo, filtered, timesteps, n_envs, intervention_penalty, correction_penalty, observe_filter,
                  store_executed, horizon, penalty_ramp, constraint, lagrangian_lr, lagrangian_warmup)
    validate_env_id(env_id)
    if residual is not None:
        from agents.residual import BASES, DEFAULT_SCALE

        residual_scale = DEFAULT_SCALE if residual_scale is None else residual_scale
        if residual not in BASES:
            raise ValueError(f"--residual must be one of {BASES}, got {residual!r}")
        if not residual_scale > 0:
            raise ValueError(f"--residual-scale must be > 0, got {residual_scale}")
        if vectorized:
            raise ValueError("--residual runs its controller per env: not with --vectorized")
    hp = load_hyperparameters(algo, overrides)
    filter_kwargs: dict[str, Any] | None = None
    if filtered:
        filter_kwargs = {"intervention_penalty": intervention_penalty}
        if horizon is not None:
            filter_kwargs["horizon"] = horizon
        validate_filter_kwargs(filter_kwargs)
    feedback_kwargs = {"correction_penalty": correction_penalty, "observe_filter": observe_filter}
    torch.set_num_threads(threads)
    set_random_seed(seed)
    out.mkdir(parents=True, exist_ok=True)
    config: dict[str, Any] = dict(
        algo=algo, env=env_id, filter=filtered, timesteps=timesteps, seed=seed,
        intervention_penalty=intervention_penalty, correction_penalty=correction_penalty,
        observe_filter=observe_filter, store_executed=store_executed, horizon=horizon,
        penalty_ramp=None if penalty_ramp is None else [float(v) for v in penalty_ramp],
        residual=residual, residual_scale=float(residual_scale) if residual else None,
        constraint=None, lagrangian_lr=None, lagrangian_warmup=None, n_envs=n_envs, subproc=subproc,
        vectorized=vectorized, threads=threads,
        eval_freq=eval_freq, eval_episodes=eval_episodes, eval_seed=eval_seed,
        env_kwargs={k: _plain(v) for k, v in (env_kwargs or {}).items()},
        hyperparameters=hp, monitor_keys=list(MONITOR_KEYS),
    )
    lagrangian = None
    if constraint is not None:
        from agents.lagrangian import DEFAULT_LR, parse_constraint

        lagrangian = parse_constraint(constraint)
        config["constraint"] = lagrangian.spec
        config["lagrangian_lr"] = float(DEFAULT_LR if lagrangian_lr is None else lagrangian_lr)
        config["lagrangian_warmup"] = int(lagrangian_warmup or 0)
    (out / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))

    env_args = {"filtered": filtered, "filter_kwargs": filter_kwargs, "feedback_kwargs": feedback_kwargs,
                "env_kwargs": env_kwargs,
                "residual": None if residual is None else {"base": residual, "scale": float(residual_scale)}}
    if vectorized:
        venv = _vector_env(env_id, n_envs, seed, filtered, filter_kwargs, feedback_kwargs, env_kwargs, out)
    else:
        venv = make_vec_env(
            env_factory(env_id, **env_args), n_envs=n_envs, seed=seed, monitor_dir=str(out / "monitor"),
            monitor_kwargs={"info_keywords": MONITOR_KEYS},
            vec_env_cls=SubprocVecEnv if subproc else DummyVecEnv,
        )
    lag_cb = None
    if lagrangian is not None:
        from agents.lagrangian import LagrangianCallback, LagrangianVecEnv

        venv = LagrangianVecEnv(venv, lagrangian.signal)
        lag_cb = LagrangianCallback(venv, lagrangian.limit, config["lagrangian_lr"],
                                    history_csv=out / "lagrangian.csv", warmup=config["lagrangian_warmup"])
    eval_env = make_env(env_id, **env_args)
    if store_executed:
        from agents.buffers import ExecutedActionReplayBuffer

        robot = eval_env.unwrapped.params.robot
        hp["replay_buffer_class"] = ExecutedActionReplayBuffer
        hp["replay_buffer_kwargs"] = {**hp.get("replay_buffer_kwargs", {}), "u_max": (robot.v_max, robot.omega_max)}
    model = build_model(algo, venv, hp, seed)
    model.set_logger(configure(str(out), ["stdout", "csv", "tensorboard"]))
    safety = SafetyMetricsCallback(out / "episodes.csv")
    evaluator = SeededEvalCallback(eval_env, eval_seed, eval_episodes, max(eval_freq // n_envs, 1),
                                   out / "best_model.zip")
    checkpoints = CheckpointCallback(max(checkpoint_freq // n_envs, 1), str(out / "checkpoints"), name_prefix=algo)
    callbacks = [safety, evaluator, checkpoints]
    if penalty_ramp is not None:
        callbacks.append(PenaltyRampCallback(correction_penalty, intervention_penalty, *penalty_ramp))
    if lag_cb is not None:
        callbacks.append(lag_cb)
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps, callback=CallbackList(callbacks),
                progress_bar=progress)
    wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    final = summarise(evaluate(eval_env, model, eval_episodes, seed=eval_seed, progress=False))
    if evaluator.history:
        with (out / "eval.csv").open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(evaluator.history[0]))
            writer.writeheader()
            writer.writerows(evaluator.history)
    summary = {"config": config, "wall_time_s": wall, "steps_per_s": timesteps / wall,
               **safety.totals(), **(lag_cb.totals() if lag_cb else {}), "final_eval": final}
    if store_executed:
        summary["buffer_actions_replaced"] = int(model.replay_buffer.replaced)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    model.logger.close()  # the CSV / TensorBoard files SB3's logger keeps open
    venv.close()
    eval_env.close()
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m agents.train", description=__doc__.splitlines()[0])
    parser.add_argument("--algo", required=True, help="ppo | sac | td3")
    parser.add_argument("--env", required=True, help="registered env id, e.g. cbf_gym/UnicycleNav-v0")
    parser.add_argument("--filter", choices=("on", "off"), required=True)
    parser.add_argument("--timesteps", type=int, required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--env-kwargs", nargs="+", default=[], metavar="KEY=VALUE",
                        help="gym.make keyword arguments, values read as YAML (RL Zoo's flag), e.g. level=2")
    parser.add_argument("--intervention-penalty", type=float, default=0.0, help="per intervened step (filter on)")
    parser.add_argument("--correction-penalty", type=float, default=0.0,
                        help="k in r - k*|u_exec - u_prop|, physical units (filter on)")
    parser.add_argument("--penalty-ramp", type=float, nargs=2, default=None, metavar=("START", "END"),
                        help="warm-up: penalties 0 before START, full from END (fractions of --timesteps)")
    parser.add_argument("--observe-filter", action="store_true", help="append what the filter did to the obs")
    parser.add_argument("--residual", choices=("clf", "clf-paper"), default=None,
                        help="learn a residual on this nominal controller (agents.residual)")
    parser.add_argument("--residual-scale", type=float, default=None,
                        help="largest residual [normalised units] (default: agents.residual.DEFAULT_SCALE)")
    parser.add_argument("--store-executed", action="store_true", help="SAC/TD3: store the executed action")
    parser.add_argument("--horizon", type=float, default=None,
                        help="filter horizon T [s] (0: one-step filter; default: the filter's default)")
    parser.add_argument("--constraint", default=None, metavar="SIGNAL:D",
                        help="per-episode cost limit with a learned multiplier: collision:D | intervention:D "
                             "(rate) | correction:D (agents.lagrangian)")
    parser.add_argument("--lagrangian-lr", type=float, default=None,
                        help="dual-ascent step of the multiplier (default agents.lagrangian.DEFAULT_LR)")
    parser.add_argument("--lagrangian-warmup", type=int, default=None, metavar="STEPS",
                        help="env steps with the multiplier held at 0 before dual ascent starts (default 0)")
    parser.add_argument("--n-envs", type=int, default=1)
    parser.add_argument("--subproc", action="store_true", help="SubprocVecEnv instead of DummyVecEnv")
    parser.add_argument("--vectorized", action="store_true",
                        help="the native batched env + VectorSafetyFilter (cbf_gym.sb3.VecEnvAdapter)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="hyperparameter override")
    parser.add_argument("--eval-freq", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--eval-seed", type=int, default=10_000)
    parser.add_argument("--checkpoint-freq", type=int, default=50_000)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 suits a 2-core machine)")
    parser.add_argument("--level", type=int, default=None, help="alias of --env-kwargs level=N")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.algo not in ALGOS:
        parser.exit(2, f"error: --algo must be one of {ALGOS}, got {args.algo!r}\n")
    try:
        env_kwargs = merge_level(parse_env_kwargs(args.env_kwargs), args.level) or None
        summary = train(
            args.algo, args.env, args.filter == "on", args.timesteps, args.seed, args.out,
            intervention_penalty=args.intervention_penalty, n_envs=args.n_envs, subproc=args.subproc,
            overrides=args.set, eval_freq=args.eval_freq, eval_episodes=args.eval_episodes,
            eval_seed=args.eval_seed, checkpoint_freq=args.checkpoint_freq, threads=args.threads,
            progress=not args.no_progress, env_kwargs=env_kwargs, correction_penalty=args.correction_penalty,
            observe_filter=args.observe_filter, store_executed=args.store_executed, horizon=args.horizon,
            vectorized=args.vectorized, penalty_ramp=args.penalty_ramp, residual=args.residual,
            residual_scale=args.residual_scale, constraint=args.constraint, lagrangian_lr=args.lagrangian_lr,
            lagrangian_warmup=args.lagrangian_warmup,
        )
    except ValueError as exc:
        parser.exit(2, f"error: {exc}\n")
    fe = summary["final_eval"]
    print(f"done in {summary['wall_time_s']:.0f} s: training collisions {summary['train_collisions']:.0f}, "
          f"final success {fe['success_rate']:.0%}, collisions {fe['collision_rate']:.0%}, "
          f"intervention rate {fe['intervention_rate']:.1%}"
          + (f", final lambda {summary['lagrangian_lambda_final']:.4g}" if args.constraint else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
