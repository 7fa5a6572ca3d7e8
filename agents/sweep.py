r"""Sweeps on Ray Tune: every trial is one ``agents.train`` run plus its evaluation, the table rebuilt as trials end.

Usage::

    python -m agents.sweep --config agents/configs/sweeps/ppo_level1.yaml [--out runs/sweeps/x] \\
        [--max-concurrent 1] [--num-cpus 2] [--address auto|ray://host:10001] [--restart]

Ray starts on this machine by default (``ray.init(num_cpus=...)``, no dashboard; each trial takes
``cpus_per_trial`` CPUs, so the cores bound the concurrency, and ``--max-concurrent`` bounds it further);
``--address`` joins an existing Ray cluster instead. A sweep that was stopped (Ctrl-C, a crash, a lost node) is
resumed from ``<out>/ray`` with ``Tuner.restore`` when run again with the same ``--out``: finished trials keep
their results, unfinished ones start over (``--restart`` discards the old state).

The config (YAML) has up to two sources of trials, both optional:

* ``experiment``: keyword arguments of :func:`agents.trials.build_trials` (algorithms × filter settings ×
  signal variants × seeds, plus baselines);
* ``grid``: ``base`` (keyword arguments of :func:`agents.train.train`) and ``axes`` (name → list of values), whose
  cartesian product is added (e.g. a sweep over ``correction_penalty``); combinations that ``train`` rejects are
  skipped and listed. Two kinds of axis are not ``train`` keywords: ``train_level`` (the env's ``level`` in
  ``env_kwargs``, labelled ``train_level=N``; without that axis the label names the level of ``env_kwargs``,
  1 where they name none, as for every run), and a *bundle*: any other name whose values are mappings of
  ``train`` keywords, each merged into the trial as one setting (e.g. ``setting: [{filtered: false},
  {filtered: true, constraint: "intervention:0.10", observe_filter: true}]``; the signals label tells them apart).

and ``evaluation`` (``eval_episodes``, ``eval_seed``, ``eval_levels``), ``name``, ``out``, ``max_concurrent``,
``cpus_per_trial``. Results (``records/``, ``results.md``, ``results.json``, the PNGs) land in ``out`` exactly as
:mod:`agents.experiment` writes them; with a multi-node cluster, records are also sent back to the driver with each
trial's result, so the table is complete although run folders stay on the nodes that trained them.
"""

from __future__ import annotations

import argparse
import inspect
import itertools
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from agents.lagrangian import constraint_label
from agents.residual import DEFAULT_SCALE
from agents.trials import build_trials, run_trial, train_level, with_train_level, write_results

__all__ = ["StreamResults", "describe_signals", "grid_trials", "load_config", "main", "run_sweep", "run_trials"]

_CONFIG_KEYS = {"name", "out", "experiment", "grid", "evaluation", "max_concurrent", "cpus_per_trial"}


def load_config(path: str | Path) -> dict[str, Any]:
    """Read and check a sweep config (see the module docstring).

    Raises:
        ValueError: For a missing file, unknown keys, or a config without trials.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--config {path}: no such file")
    cfg = yaml.safe_load(path.read_text()) or {}
    if not isinstance(cfg, dict):
        raise ValueError(f"--config {path}: expected a mapping, got {type(cfg).__name__}")
    unknown = sorted(set(cfg) - _CONFIG_KEYS)
    if unknown:
        raise ValueError(f"--config {path}: unknown keys {unknown}; allowed: {sorted(_CONFIG_KEYS)}")
    if "experiment" not in cfg and "grid" not in cfg:
        raise ValueError(f"--config {path}: needs an 'experiment' or a 'grid' section")
    cfg.setdefault("name", path.stem)
    cfg.setdefault("out", f"runs/sweeps/{cfg['name']}")
    return cfg


def describe_signals(kw: dict[str, Any]) -> str:
    """A trial's training signals as a table label, e.g. ``correction(k=0.3)+observe`` (``none`` without any).

    Example:
        >>> describe_signals({"intervention_penalty": 0.1, "observe_filter": True})
        'indicator(p=0.1)+observe'
        >>> describe_signals({"residual": "clf", "correction_penalty": 1.0, "penalty_ramp": [0.1, 0.5]})
        'residual(clf,0.5)+correction(k=1.0)+ramp(0.1-0.5)'
        >>> describe_signals({"constraint": "intervention:0.10", "observe_filter": True})
        'constraint(intervention<=0.10)+observe'
        >>> describe_signals({"constraint": "intervention:0.07", "lagrangian_lr": 0.5, "lagrangian_warmup": 75000})
        'constraint(intervention<=0.07,lr=0.5,warmup=75000)'

    The multiplier's step and warm-up are named only where they differ from the defaults
    (:func:`agents.lagrangian.constraint_label`), so runs with the defaults keep their earlier label.
    """
    parts = []
    if kw.get("residual"):
        parts.append(f"residual({kw['residual']},{float(kw.get('residual_scale') or DEFAULT_SCALE):g})")
    if kw.get("intervention_penalty"):
        parts.append(f"indicator(p={kw['intervention_penalty']})")
    if kw.get("correction_penalty"):
        parts.append(f"correction(k={kw['correction_penalty']})")
    if kw.get("constraint"):
        signal, _, limit = str(kw["constraint"]).partition(":")
        parts.append(constraint_label(signal, limit, kw.get("lagrangian_lr"), kw.get("lagrangian_warmup")))
    if kw.get("penalty_ramp"):
        parts.append("ramp({:g}-{:g})".format(*kw["penalty_ramp"]))
    if kw.get("observe_filter"):
        parts.append("observe")
    if kw.get("store_executed"):
        parts.append("executed")
    return "+".join(parts) or "none"


def grid_trials(base: dict[str, Any], axes: dict[str, Sequence[Any]]) -> tuple[list[dict[str, Any]], list[str]]:
    """The cartesian product of ``axes`` over ``base`` (``train()`` keyword arguments) as trials.

    Returns:
        ``(trials, skipped)``: combinations :func:`agents.train.check_options` rejects are skipped, with why.
    """
    from agents.train import check_options, train

    keywords = set(inspect.signature(train).parameters) - {"out"}
    bundles = set()
    for key, values in axes.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"grid axis {key!r} must be a non-empty list, got {values!r}")
        if key in keywords or key == _LEVEL_AXIS:
            continue
        if not all(isinstance(v, dict) for v in values):
            raise ValueError(f"grid axis {key!r} is not a keyword of agents.train.train (nor train_level), so its "
                             f"values must be mappings of train keywords (a bundle), got {values!r}")
        bad = sorted({k for v in values for k in v} - keywords - {_LEVEL_AXIS})
        if bad:
            raise ValueError(f"grid axis {key!r}: {bad} are not keywords of agents.train.train")
        bundles.add(key)
    trials, skipped = [], []
    names = list(axes)
    for combo in itertools.product(*(axes[n] for n in names)):
        kw = {"progress": False, "eval_freq": 10**9, "eval_episodes": 20, **base}
        for n, v in zip(names, combo, strict=True):
            kw.update(v if n in bundles else {n: v})
        if _LEVEL_AXIS in kw:
            kw["env_kwargs"] = {**(kw.get("env_kwargs") or {}), "level": int(kw.pop(_LEVEL_AXIS))}
        others = [f"{n}={v}" for n, v in zip(names, combo, strict=True)
                  if n not in (*_SIGNALS, "seed", "filtered", *bundles)]
        tag = ",".join([describe_signals(kw), *others])  # names the run folder, as before the level label
        level = train_level(kw.get("env_kwargs"))
        label = tag if _LEVEL_AXIS in names else with_train_level(tag, kw.get("env_kwargs"))
        try:
            check_options(**{k: v for k, v in kw.items() if k in _CHECKED})
        except ValueError as exc:
            skipped.append(f"{tag}: {exc}")
            continue
        # no horizon given: the filter's default, the horizon layer (``horizon=0`` is the one-step filter)
        filt = "off" if not kw.get("filtered") else ("one-step" if kw.get("horizon") == 0 else "horizon")
        name = f"{kw['algo']}_{filt}_{tag}_s{kw.get('seed', 0)}"
        name = "".join(c if c.isalnum() or c in "._-" else "-" for c in name)
        trials.append({"name": name, "train": kw, "tags": {"algo": kw["algo"], "filter": filt, "variant": label,
                                                           "train_level": level, "seed": int(kw.get("seed", 0))}})
    return trials, skipped


_LEVEL_AXIS = "train_level"  # grid axis: the training env's level (env_kwargs["level"])
_SIGNALS = ("intervention_penalty", "correction_penalty", "penalty_ramp", "observe_filter", "store_executed",
            "residual", "residual_scale", "constraint", "lagrangian_lr", "lagrangian_warmup")
_CHECKED = ("algo", "filtered", "timesteps", "n_envs", "intervention_penalty", "correction_penalty",
            "observe_filter", "store_executed", "horizon", "penalty_ramp", "constraint", "lagrangian_lr",
            "lagrangian_warmup")


try:  # ray is the optional `cluster` extra; without it this module imports but cannot run a sweep
    from ray.tune import Callback as _Callback
except ImportError:  # pragma: no cover
    _Callback = object  # type: ignore[assignment,misc]


class StreamResults(_Callback):  # type: ignore[misc,valid-type]
    """Ray Tune callback: store each trial's record as it reports and rebuild the table and plots.

    Args:
        out: The results folder.
        header: First line of ``results.md``.
    """

    def __init__(self, out: Path, header: str) -> None:
        self.out, self.header = Path(out), header

    def on_trial_result(self, iteration: int, trials: list[Any], trial: Any, result: dict[str, Any],
                        **info: Any) -> None:
        """Write the record carried by ``result`` and refresh ``results.md`` / ``results.json`` / the PNGs."""
        record = json.loads(result["record_json"])
        (self.out / "records").mkdir(parents=True, exist_ok=True)
        (self.out / "records" / f"{record['name']}.json").write_text(json.dumps(record, indent=1) + "\n")
        write_results(self.out, self.header)


def _trainable(config: dict[str, Any]) -> None:
    from ray import tune

    record = run_trial(config["trial"], Path(config["out"]), **config["evaluation"])
    l1 = record["eval"].get("L1/on", {})
    tune.report({"record_json": json.dumps(record, default=str), "success_rate": l1.get("success_rate", float("nan")),
                 "collision_rate": l1.get("collision_rate", float("nan")),
                 "intervention_rate": l1.get("intervention_rate", float("nan"))})


def run_trials(
    trials: list[dict[str, Any]],
    out: Path,
    evaluation: dict[str, Any],
    max_concurrent: int = 1,
    address: str | None = None,
    num_cpus: int | None = None,
    cpus_per_trial: float = 1.0,
    name: str = "sweep",
    restart: bool = False,
    header: str = "",
) -> Any:
    """Run ``trials`` on Ray Tune (resuming ``out/ray/<name>`` if it exists) and write the results into ``out``.

    Args:
        trials: Trials as built by :func:`agents.trials.build_trials` or :func:`grid_trials`.
        out: Results folder (absolute paths are used throughout, as Ray requires).
        evaluation: ``eval_episodes``, ``eval_seed``, ``eval_levels`` for :func:`agents.trials.run_trial`.
        max_concurrent: Trials at a time, >= 1.
        address: A Ray cluster to join (``None``: start Ray locally).
        num_cpus: CPUs of a local Ray (``None``: all of this machine's).
        cpus_per_trial: CPUs each trial reserves.
        name: The Ray experiment's name (its folder under ``out/ray``).
        restart: Ignore a previous state and start over.
        header: First line of ``results.md``.

    Returns:
        Ray's ``ResultGrid``.
    """
    import ray
    from ray import tune

    if max_concurrent < 1:
        raise ValueError(f"--max-concurrent must be >= 1, got {max_concurrent}")
    if not trials:
        raise ValueError("the sweep has no trials")
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    storage = out / "ray"
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address)
        else:
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        trainable = tune.with_resources(_trainable, {"cpu": cpus_per_trial})
        path = storage / name
        if not restart and tune.Tuner.can_restore(str(path)):
            print(f"resuming the sweep in {path}")
            tuner = tune.Tuner.restore(str(path), trainable, resume_unfinished=True, resume_errored=True)
        else:
            param_space = {"trial": tune.grid_search(trials), "out": str(out), "evaluation": dict(evaluation)}
            tuner = tune.Tuner(
                trainable, param_space=param_space,
                tune_config=tune.TuneConfig(max_concurrent_trials=max_concurrent,
                                            trial_dirname_creator=lambda t: t.config["trial"]["name"],
                                            trial_name_creator=lambda t: t.config["trial"]["name"]),
                run_config=tune.RunConfig(name=name, storage_path=str(storage), verbose=1,
                                          callbacks=[StreamResults(out, header)],
                                          failure_config=tune.FailureConfig(max_failures=0)),
            )
        results = tuner.fit()
    finally:
        if started:
            ray.shutdown()
    write_results(out, header)
    return results


def run_sweep(config: dict[str, Any], out: Path | None = None, max_concurrent: int | None = None,
              address: str | None = None, num_cpus: int | None = None, restart: bool = False) -> list[dict[str, Any]]:
    """Build a config's trials, run them on Ray and return the records (arguments override the config's)."""
    trials: list[dict[str, Any]] = []
    skipped: list[str] = []
    if "experiment" in config:
        exp = dict(config["experiment"])
        if isinstance(exp.get("timesteps"), int):
            exp["timesteps"] = dict.fromkeys(exp.get("algos", ["ppo"]), exp["timesteps"])
        t, s = build_trials(**exp)
        trials += t
        skipped += s
    if "grid" in config:
        t, s = grid_trials(dict(config["grid"].get("base", {})), dict(config["grid"].get("axes", {})))
        trials += t
        skipped += s
    for note in skipped:
        print(f"skipped: {note}")
    out = Path(out or config["out"]).resolve()
    evaluation = {"eval_episodes": 100, "eval_seed": 50_000, "eval_levels": [1, 2], **config.get("evaluation", {})}
    header = (f"Sweep `{config['name']}`: {len(trials)} trials; evaluation on {evaluation['eval_episodes']} held-out "
              f"scenes (seeds from {evaluation['eval_seed']}) at levels {evaluation['eval_levels']}, with and "
              f"without the filter.")
    run_trials(trials, out, evaluation, max_concurrent=max_concurrent or int(config.get("max_concurrent", 1)),
               address=address, num_cpus=num_cpus, cpus_per_trial=float(config.get("cpus_per_trial", 1.0)),
               name=str(config["name"]), restart=restart, header=header)
    return [json.loads(p.read_text()) for p in sorted((out / "records").glob("*.json"))]


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m agents.sweep", description=__doc__.splitlines()[0])
    parser.add_argument("--config", required=True, type=Path, help="agents/configs/sweeps/<name>.yaml")
    parser.add_argument("--out", type=Path, default=None, help="results folder (default: the config's out)")
    parser.add_argument("--max-concurrent", type=int, default=None, help="trials at a time (default: config, 1)")
    parser.add_argument("--num-cpus", type=int, default=None, help="CPUs of the local Ray (default: all)")
    parser.add_argument("--address", default=None, help="join this Ray cluster instead of starting one")
    parser.add_argument("--restart", action="store_true", help="start over instead of resuming")
    args = parser.parse_args(argv)
    try:
        config = load_config(args.config)
        records = run_sweep(config, args.out, args.max_concurrent, args.address, args.num_cpus, args.restart)
    except ValueError as exc:
        parser.exit(2, f"error: {exc}\n")
    print(f"{len(records)} trial records in {Path(args.out or config['out']).resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
