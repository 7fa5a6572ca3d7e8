r"""The safe-RL experiment: algorithms × filter settings × training signals × seeds, each evaluated four ways.

Usage::

    python -m agents.experiment --algos ppo sac td3 --filters off one-step horizon \\
        --variants none indicator correction correction+observe --seeds 0 1 2 \\
        --timesteps ppo=500000 sac=100000 td3=100000 --out runs/experiment [--max-concurrent 1] [--address ...]

Every combination is one trial (:func:`run_trial`): :func:`agents.train.train`, then the final model evaluated with
and without the filter on the same held-out scenes (seeds from ``--eval-seed``) at each of ``--eval-levels``.
Trials run on Ray Tune (:mod:`agents.sweep`; ``--runner serial`` runs them one after another in this process).
Filter off is trained with variant ``none`` only (the signals need a filter). Each record's signal label ends
with its training level (``correction+observe,train_level=1``; :func:`agents.trials.with_train_level`). Results
stream into ``--out`` as trials finish: ``records/<trial>.json``, ``results.json``, ``results.md`` (the table,
means ± std over seeds) and ``learning_curves.png`` / ``intervention_rate.png``.

Variants (:data:`VARIANTS`): ``none``; ``indicator`` (``--indicator-penalty`` per intervened step);
``correction`` (``--correction-penalty`` k·‖u_exec − u_prop‖); ``correction+observe`` (plus the filter
observation); ``correction+observe+executed`` (plus the executed action in the replay buffer, SAC/TD3 only).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from agents.factory import parse_env_kwargs, validate_env_id
from agents.trials import FILTERS, VARIANTS, build_trials, report, run_trial, write_results

__all__ = ["FILTERS", "VARIANTS", "build_trials", "main", "report", "run_experiment", "run_trial", "write_results"]

def run_experiment(trials: Sequence[dict[str, Any]], out: Path, eval_episodes: int = 100, eval_seed: int = 50_000,
                   eval_levels: Sequence[int] = (1, 2), runner: str = "ray", max_concurrent: int = 1,
                   address: str | None = None, header: str = "") -> list[dict[str, Any]]:
    """Run every trial (on Ray Tune, or serially) and write the results; returns the records."""
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    evaluation = {"eval_episodes": eval_episodes, "eval_seed": eval_seed, "eval_levels": list(eval_levels)}
    if runner == "ray":
        import hashlib

        from agents.sweep import run_trials

        # one Ray experiment per trial set, so a rerun of the same command resumes it and another set starts anew
        digest = hashlib.sha1(json.dumps([t["name"] for t in trials]).encode()).hexdigest()[:8]
        run_trials(list(trials), out, evaluation, max_concurrent=max_concurrent, address=address, header=header,
                   name=f"experiment-{digest}")
    elif runner == "serial":
        for trial in trials:
            if not (out / "records" / f"{trial['name']}.json").is_file():  # finished trials are kept
                run_trial(trial, out, **evaluation)
            write_results(out, header)
    else:
        raise ValueError(f"--runner must be ray or serial, got {runner!r}")
    return write_results(out, header)


def parse_timesteps(items: Sequence[str], algos: Sequence[str]) -> dict[str, int]:
    """``["100000"]`` (every algo) or ``["ppo=100000", "sac=20000"]`` → algo → steps."""
    out: dict[str, int] = {}
    for item in items:
        key, sep, value = item.rpartition("=")
        try:
            steps = int(float(value))
        except ValueError as exc:
            raise ValueError(f"--timesteps expects N or algo=N, got {item!r}") from exc
        if steps <= 0:
            raise ValueError(f"--timesteps must be > 0, got {item!r}")
        for algo in ([key] if sep else algos):
            out[algo] = steps
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m agents.experiment", description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["ppo"])
    parser.add_argument("--filters", nargs="+", default=["off", "one-step"], help=f"of {FILTERS}")
    parser.add_argument("--variants", nargs="+", default=["none", "indicator", "correction", "correction+observe"],
                        help=f"of {VARIANTS}")
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--timesteps", nargs="+", default=["100000"], help="N, or algo=N per algorithm")
    parser.add_argument("--env", default="cbf_gym/UnicycleNav-v0")
    parser.add_argument("--env-kwargs", nargs="+", default=[], metavar="KEY=VALUE", help="training env kwargs")
    parser.add_argument("--level", type=int, default=1, help="training level (alias of --env-kwargs level=N)")
    parser.add_argument("--eval-levels", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--eval-seed", type=int, default=50_000)
    parser.add_argument("--indicator-penalty", type=float, default=0.1)
    parser.add_argument("--correction-penalty", type=float, default=0.1)
    parser.add_argument("--horizon", type=float, default=3.0, help="filter horizon [s] of the 'horizon' setting")
    parser.add_argument("--n-envs", type=int, default=4, help="PPO's parallel envs (SAC/TD3 use 1)")
    parser.add_argument("--vectorized", action="store_true", help="PPO on the native batched env (agents.train)")
    parser.add_argument("--baselines", nargs="*", default=["clf", "clf-paper", "random"])
    parser.add_argument("--runner", choices=("ray", "serial"), default="ray")
    parser.add_argument("--max-concurrent", type=int, default=1, help="Ray trials at a time")
    parser.add_argument("--address", default=None, help="join this Ray cluster instead of starting one")
    parser.add_argument("--out", type=Path, default=Path("runs/experiment"))
    args = parser.parse_args(argv)
    try:
        validate_env_id(args.env)
        env_kwargs = parse_env_kwargs(args.env_kwargs)
        if "level" in env_kwargs and env_kwargs["level"] != args.level and "--level" in (argv or sys.argv):
            raise ValueError(f"--level {args.level} contradicts --env-kwargs level={env_kwargs['level']}")
        env_kwargs.setdefault("level", args.level)
        steps = parse_timesteps(args.timesteps, args.algos)
        trials, skipped = build_trials(args.algos, args.filters, args.variants, args.seeds, steps, args.env,
                                       env_kwargs, args.indicator_penalty, args.correction_penalty, args.horizon,
                                       args.n_envs, args.baselines, args.vectorized)
    except ValueError as exc:
        parser.exit(2, f"error: {exc}\n")
    for note in skipped:
        print(f"skipped: {note}")
    header = (f"Env `{args.env}`, trained with {env_kwargs}; indicator penalty {args.indicator_penalty} per "
              f"intervened step, correction penalty k = {args.correction_penalty}; every final model "
              f"evaluated (deterministic) on {args.eval_episodes} held-out scenes (seeds from {args.eval_seed}) at "
              f"levels {args.eval_levels}, with and without the filter.")
    records = run_experiment(trials, args.out, args.eval_episodes, args.eval_seed, args.eval_levels, args.runner,
                             args.max_concurrent, args.address, header)
    print(report(records, header))
    return 0


if __name__ == "__main__":
    sys.exit(main())
