r"""Evaluate finished ``agents.train`` runs with the experiment's protocol and table, without training again.

Usage::

    python -m agents.collect runs/final/ppo_horizon_s0 runs/final/ppo_horizon_s1 ... --out docs/experiment/x \\
        [--eval-episodes 100] [--eval-seed 50000] [--eval-levels 1 2] [--header "..."]

For runs trained by hand (or on another machine) the same way :func:`agents.trials.run_trial` evaluates the
trials it trains: each run's ``model.zip`` with and without the filter it was trained with (a run trained
without one: through the one-step filter) on the same held-out scenes at each level, its training totals from
``summary.json`` and its learning curve from ``episodes.csv``. Runs that differ only in their seed form one row
(means ± std); the label is built from ``config.yaml``: the signals (:func:`agents.sweep.describe_signals`), any
env kwargs besides the level, and the training level (``train_level=N``; 1 where the config names none). Writes
``records/<run>.json``, ``results.json``, ``results.md`` and the PNGs into ``--out`` (a run already recorded
there is not evaluated again).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from agents.residual import residual_kwargs
from agents.sweep import describe_signals
from agents.trials import _curve, _evaluate, report, train_level, with_train_level, write_results

__all__ = ["collect", "main", "record_from_run"]

_TRAIN_KEYS = ("train_steps", "train_episodes", "train_collisions", "train_collisions_with_all_qps_feasible",
               "train_infeasible_steps", "train_intervention_rate", "wall_time_s", "steps_per_s",
               "lagrangian_lambda_final", "lagrangian_lambda_max")


def _tags(config: dict[str, Any]) -> dict[str, Any]:
    if not config.get("filter"):
        filt = "off"
    else:
        filt = "one-step" if config.get("horizon") == 0 else "horizon"
    variant = describe_signals(config)
    extra = {k: v for k, v in (config.get("env_kwargs") or {}).items() if k != "level"}
    if extra:
        variant += "," + ",".join(f"{k}={v}" for k, v in sorted(extra.items()))
    env_kwargs = config.get("env_kwargs")  # old runs name no level when they trained on the default, 1
    return {"algo": config["algo"], "filter": filt, "variant": with_train_level(variant, env_kwargs),
            "train_level": train_level(env_kwargs), "seed": int(config.get("seed", 0))}


def record_from_run(run_dir: Path, eval_episodes: int = 100, eval_seed: int = 50_000,
                    eval_levels: Sequence[int] = (1, 2)) -> dict[str, Any]:
    """The experiment record of one finished run folder (evaluated four ways per level).

    Raises:
        ValueError: If ``run_dir`` lacks ``config.yaml``, ``summary.json`` or ``model.zip``.
    """
    run_dir = Path(run_dir)
    missing = [n for n in ("config.yaml", "summary.json", "model.zip") if not (run_dir / n).is_file()]
    if missing:
        raise ValueError(f"{run_dir} is not a finished agents.train run: no {', '.join(missing)}")
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    tags = _tags(config)
    record: dict[str, Any] = {"name": run_dir.name, **tags, "eval": {},
                              **{k: summary[k] for k in _TRAIN_KEYS if k in summary},
                              "timesteps": int(config["timesteps"]), "dir": str(run_dir),
                              "curve": _curve(run_dir / "episodes.csv"), "train_kwargs": config}
    horizon = config.get("horizon")
    filter_kwargs = {} if config.get("filter") and horizon is None else {"horizon": float(horizon or 0.0)}
    env_kwargs = dict(config.get("env_kwargs") or {})
    for level in eval_levels:
        for filtered in (True, False):
            record["eval"][f"L{level}/{'on' if filtered else 'off'}"] = _evaluate(
                config["env"], str(run_dir / "model.zip"), filtered, eval_episodes, eval_seed,
                {**env_kwargs, "level": level}, bool(config.get("observe_filter")), filter_kwargs or None,
                residual_kwargs(config))
    record["eval_protocol"] = {"episodes": eval_episodes, "seed": eval_seed, "levels": list(eval_levels)}
    return record


def collect(run_dirs: Sequence[Path], out: Path, eval_episodes: int = 100, eval_seed: int = 50_000,
            eval_levels: Sequence[int] = (1, 2), header: str = "") -> list[dict[str, Any]]:
    """Record every run (skipping those already in ``out/records``) and rebuild the results; returns the records."""
    out = Path(out)
    (out / "records").mkdir(parents=True, exist_ok=True)
    for run_dir in run_dirs:
        path = out / "records" / f"{Path(run_dir).name}.json"
        if path.is_file():
            continue
        record = record_from_run(Path(run_dir), eval_episodes, eval_seed, eval_levels)
        path.write_text(json.dumps(record, indent=1, default=str) + "\n")
        write_results(out, header)
    return write_results(out, header)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m agents.collect", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="agents.train output folders")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--eval-episodes", type=int, default=100)
    parser.add_argument("--eval-seed", type=int, default=50_000)
    parser.add_argument("--eval-levels", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--header", default="")
    args = parser.parse_args(argv)
    if args.eval_episodes < 1:
        parser.exit(2, f"error: --eval-episodes must be >= 1, got {args.eval_episodes}\n")
    header = args.header or (f"Every final model evaluated (deterministic) on {args.eval_episodes} held-out scenes "
                             f"(seeds from {args.eval_seed}) at levels {args.eval_levels}, with and without the "
                             "filter it was trained with.")
    try:
        records = collect(args.runs, args.out, args.eval_episodes, args.eval_seed, args.eval_levels, header)
    except ValueError as exc:
        parser.exit(2, f"error: {exc}\n")
    print(report(records, header))
    return 0


if __name__ == "__main__":
    sys.exit(main())
