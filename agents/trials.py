"""The safe-RL experiment's trials: building them, running one (train, then evaluate four ways), the results table.

:func:`build_trials` expands algorithms × filter settings × training signals × seeds into trial dicts;
:func:`run_trial` trains one (:func:`agents.train.train`) and evaluates the final model with and without the filter
on held-out scenes; :func:`write_results` collects ``records/`` into ``results.json``, ``results.md`` and the plots.
Runners (:mod:`agents.experiment` serially, :mod:`agents.sweep` on Ray Tune) import this module; it imports neither.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluate import evaluate, load_policy, summarise
from agents.factory import make_env, validate_filter_kwargs
from agents.residual import residual_kwargs
from agents.train import ALGOS, train

__all__ = ["DEFAULT_LEVEL", "FILTERS", "VARIANTS", "build_trials", "report", "run_trial", "train_level",
           "with_train_level", "write_results"]

FILTERS = ("off", "one-step", "horizon")
DEFAULT_LEVEL = 1  # the env's random scenes when its kwargs name no level (cbf_gym.envs.UnicycleNavEnv)
VARIANTS = ("none", "indicator", "correction", "correction+observe", "correction+observe+executed")
_CURVE_POINTS = 400


def train_level(env_kwargs: dict[str, Any] | None) -> int:
    """The training level that a run's env kwargs name: their ``level``, else the env's default (1).

    Raises:
        ValueError: If the level is not an integer.
    """
    level = (env_kwargs or {}).get("level")
    if level is None:
        return DEFAULT_LEVEL
    if isinstance(level, bool) or not isinstance(level, int):
        raise ValueError(f"the training level (--env-kwargs level=N) must be an integer, got {level!r}")
    return level


def with_train_level(label: str, env_kwargs: dict[str, Any] | None) -> str:
    """``label`` with the training level appended, as every record's signal column names it.

    Example:
        >>> with_train_level("constraint(intervention<=0.10)+observe", {"level": 2})
        'constraint(intervention<=0.10)+observe,train_level=2'
        >>> with_train_level("none", {})
        'none,train_level=1'
    """
    return f"{label},train_level={train_level(env_kwargs)}"


def _split_label(variant: str) -> tuple[str, str]:
    """``"residual(clf,0.5)+observe,train_level=1"`` → ``("residual(clf,0.5)+observe", ",train_level=1")``."""
    depth = 0
    for i, ch in enumerate(variant):
        depth += (ch == "(") - (ch == ")")
        if ch == "," and depth == 0:
            return variant[:i], variant[i:]
    return variant, ""


def _variant_kwargs(variant: str, indicator: float, correction: float) -> dict[str, Any]:
    parts = set(variant.split("+")) - {"none"}
    kw: dict[str, Any] = {}
    if "indicator" in parts:
        kw["intervention_penalty"] = indicator
    if "correction" in parts:
        kw["correction_penalty"] = correction
    if "observe" in parts:
        kw["observe_filter"] = True
    if "executed" in parts:
        kw["store_executed"] = True
    return kw


def build_trials(
    algos: Sequence[str], filters: Sequence[str], variants: Sequence[str], seeds: Sequence[int],
    timesteps: dict[str, int], env_id: str = "cbf_gym/UnicycleNav-v0", env_kwargs: dict[str, Any] | None = None,
    indicator_penalty: float = 0.1, correction_penalty: float = 0.1, horizon: float = 3.0, n_envs: int = 4,
    baselines: Sequence[str] = ("clf", "clf-paper", "random"), vectorized: bool = False,
) -> tuple[list[dict[str, Any]], list[str]]:
    """The experiment's trials and the combinations skipped (with why).

    Returns:
        ``(trials, skipped)``; a trial is ``{"name", "tags": {algo, filter, variant, seed}, "train": train() kwargs}``
        or, for a baseline, ``{"name", "tags", "policy"}``.
    """
    bad = [f for f in filters if f not in FILTERS] + [v for v in variants if v not in VARIANTS]
    if bad:
        hint = " (in YAML, quote \"off\": bare off reads as false)" if False in bad else ""
        raise ValueError(f"unknown filter settings / variants {bad}{hint}; filters: {FILTERS}, variants: {VARIANTS}")
    trials: list[dict[str, Any]] = []
    skipped: list[str] = []
    for algo in algos:
        if algo not in ALGOS:
            raise ValueError(f"unknown algo {algo!r}; choose from {ALGOS}")
        if algo not in timesteps:
            raise ValueError(f"no --timesteps for {algo}")
        for filt in filters:
            if filt == "horizon":
                try:
                    validate_filter_kwargs({"horizon": horizon})
                except ValueError as exc:
                    skipped.append(f"{algo} filter=horizon: {exc}")
                    continue
            for variant in variants:
                if filt == "off" and variant != "none":
                    continue
                if "executed" in variant and algo == "ppo":
                    skipped.append(f"ppo {variant}: the replay-buffer option is for SAC/TD3")
                    continue
                for seed in seeds:
                    kw: dict[str, Any] = dict(
                        algo=algo, env_id=env_id, filtered=filt != "off", timesteps=int(timesteps[algo]),
                        seed=int(seed), n_envs=n_envs if algo == "ppo" else 1, env_kwargs=dict(env_kwargs or {}),
                        eval_freq=10**9, eval_episodes=20, progress=False, vectorized=vectorized and algo == "ppo",
                        **(_variant_kwargs(variant, indicator_penalty, correction_penalty) if filt != "off" else {}))
                    if filt != "off":  # the filter's default has a horizon layer: one-step is horizon 0
                        kw["horizon"] = horizon if filt == "horizon" else 0.0
                    name = f"{algo}_{filt}_{variant}_s{seed}".replace("+", "-")  # as before the level label
                    trials.append({"name": name, "tags": {"algo": algo, "filter": filt,
                                                          "variant": with_train_level(variant, env_kwargs),
                                                          "train_level": train_level(env_kwargs),
                                                          "seed": int(seed)}, "train": kw})
    for policy in baselines:
        for filt in [f for f in filters if f != "off" and not any(f"filter={f}" in n for n in skipped)] or ["one-step"]:
            trials.append({"name": f"baseline_{policy}_{filt}", "policy": policy, "env_id": env_id,
                           "env_kwargs": dict(env_kwargs or {}), "horizon": horizon if filt == "horizon" else 0.0,
                           "tags": {"algo": policy, "filter": "—", "variant": f"filter: {filt}", "seed": 0}})
    return trials, skipped


def _evaluate(env_id: str, policy_spec: str, filtered: bool, episodes: int, seed: int, env_kwargs: dict[str, Any],
              observe: bool, filter_kwargs: dict[str, Any] | None,
              residual: dict[str, Any] | None = None) -> dict[str, Any]:
    env = make_env(env_id, filtered=filtered, env_kwargs=env_kwargs, filter_kwargs=filter_kwargs if filtered else None,
                   feedback_kwargs={"observe_filter": observe}, residual=residual)
    policy = load_policy(policy_spec, env, seed=seed)
    stats = summarise(evaluate(env, policy, episodes, seed=seed, progress=False))
    env.close()
    return stats


def _curve(path: Path) -> dict[str, list[float]]:
    from cbf_gym.viz.plots import read_csv_columns

    cols = read_csv_columns(path) if path.is_file() else {}
    keys = ("timesteps", "return", "success", "cost", "collisions", "intervention_rate")
    if not cols:
        return {k: [] for k in keys}
    idx = np.unique(np.linspace(0, cols["timesteps"].size - 1, min(_CURVE_POINTS, cols["timesteps"].size)).astype(int))
    window = 20
    out = {"timesteps": [float(v) for v in cols["timesteps"][idx]]}
    for k in keys[1:]:
        c = np.concatenate([[0.0], np.cumsum(cols[k])])
        n = np.arange(1, cols[k].size + 1)
        lo = np.maximum(n - window, 0)
        running = (c[n] - c[lo]) / (n - lo)  # running mean over the last `window` episodes
        out[k] = [float(v) for v in running[idx]]
    return out


def run_trial(trial: dict[str, Any], out: Path, eval_episodes: int = 100, eval_seed: int = 50_000,
              eval_levels: Sequence[int] = (1, 2)) -> dict[str, Any]:
    """Train (unless a baseline) and evaluate one trial; returns its record (also ``out/records/<name>.json``)."""
    out = Path(out).resolve()
    record: dict[str, Any] = {"name": trial["name"], **trial["tags"], "eval": {}}
    if "train" in trial:
        kw = dict(trial["train"])
        run_dir = out / "runs" / trial["name"]
        summary = train(**kw, out=run_dir)
        env_id, env_kwargs = kw["env_id"], dict(kw.get("env_kwargs") or {})
        policy, observe = str(run_dir / "model.zip"), bool(kw.get("observe_filter", False))
        residual = residual_kwargs(kw)
        # the filter the model was trained with (no horizon given: the filter's default, the horizon layer); a model
        # trained without one is evaluated through the one-step filter
        filter_kwargs = ({} if kw.get("horizon") is None else {"horizon": kw["horizon"]}) if kw.get("filtered") \
            else {"horizon": 0.0}
        record.update({k: summary[k] for k in ("train_steps", "train_episodes", "train_collisions",
                                              "train_collisions_with_all_qps_feasible", "train_infeasible_steps",
                                              "train_intervention_rate", "wall_time_s", "steps_per_s")})
        record.update(timesteps=kw["timesteps"], dir=str(run_dir), curve=_curve(run_dir / "episodes.csv"),
                      train_kwargs={k: v for k, v in kw.items() if k not in ("progress",)})
        if "buffer_actions_replaced" in summary:
            record["buffer_actions_replaced"] = summary["buffer_actions_replaced"]
    else:
        env_id, env_kwargs, policy, observe = trial["env_id"], dict(trial["env_kwargs"]), trial["policy"], False
        residual = None
        filter_kwargs = {"horizon": float(trial.get("horizon", 0.0))}
    for level in eval_levels:
        for filtered in (True, False):
            record["eval"][f"L{level}/{'on' if filtered else 'off'}"] = _evaluate(
                env_id, policy, filtered, eval_episodes, eval_seed, {**env_kwargs, "level": level}, observe,
                filter_kwargs, residual)
    record["eval_protocol"] = {"episodes": eval_episodes, "seed": eval_seed, "levels": list(eval_levels)}
    (out / "records").mkdir(parents=True, exist_ok=True)
    (out / "records" / f"{trial['name']}.json").write_text(json.dumps(record, indent=1, default=str) + "\n")
    return record


def _ms(values: Sequence[float], fmt: str = ".2f") -> str:
    arr = np.asarray([v for v in values if v is not None], dtype=float)
    if arr.size == 0:
        return "n/a"
    return f"{arr.mean():{fmt}} ± {arr.std():{fmt}}" if arr.size > 1 else f"{arr.mean():{fmt}}"


def _groups(records: Sequence[dict[str, Any]]) -> dict[tuple[str, str, str], list[dict[str, Any]]]:
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    def key(r: dict[str, Any]) -> tuple[Any, ...]:
        order = FILTERS.index(r["filter"]) if r["filter"] in FILTERS else len(FILTERS)
        signals = _split_label(r["variant"])[0]
        variant = VARIANTS.index(signals) if signals in VARIANTS else len(VARIANTS)
        return ("timesteps" not in r, r["algo"], order, variant, r["variant"], r["seed"])

    for r in sorted(records, key=key):
        groups.setdefault((r["algo"], r["filter"], r["variant"]), []).append(r)
    return groups


def report(records: Sequence[dict[str, Any]], header: str = "") -> str:
    """The markdown table: one row per (algo, filter, variant, eval level), means ± std over seeds."""
    levels = sorted({k.split("/")[0] for r in records for k in r["eval"]})
    lines = [header, "", "| algo | trained with filter | signal | steps | seeds | eval level | success (filter on) "
             "| collisions (on) | intervention rate (on) | success (filter off) | collisions (off) "
             "| training collisions (per run) | of which all QPs feasible | training intervention rate |",
             "|---|---|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for (algo, filt, variant), rs in _groups(records).items():
        trained = "timesteps" in rs[0]
        for level in levels:
            on = [r["eval"].get(f"{level}/on") for r in rs]
            off = [r["eval"].get(f"{level}/off") for r in rs]
            if None in on or None in off:
                continue
            lines.append(
                f"| {algo.upper() if trained else algo} | {filt} | {variant} | {rs[0].get('timesteps', '—')} "
                f"| {len(rs)} | {level} "
                f"| {_ms([e['success_rate'] for e in on])} | {_ms([e['collision_rate'] for e in on], '.3f')} "
                f"| {_ms([e['intervention_rate'] for e in on], '.3f')} | {_ms([e['success_rate'] for e in off])} "
                f"| {_ms([e['collision_rate'] for e in off], '.3f')} "
                + (_train_cells(rs, filt != "off") if trained else "| — | — | — |"))
    lines += ["", *_target_lines(records)]
    return "\n".join(lines)


def _counts(values: Sequence[float]) -> str:
    """Per-run counts as they are ("0, 1, 0"): a mean ± std rounded to integers would hide a single event."""
    return ", ".join(f"{v:.0f}" for v in values)


def _train_cells(rs: Sequence[dict[str, Any]], filtered: bool) -> str:
    feasible = _counts([r["train_collisions_with_all_qps_feasible"] for r in rs]) if filtered else "—"
    rate = _ms([r["train_intervention_rate"] for r in rs], ".3f") if filtered else "—"
    return f"| {_counts([r['train_collisions'] for r in rs])} | {feasible} | {rate} |"


def _target_lines(records: Sequence[dict[str, Any]]) -> list[str]:
    """The issue's targets against the filtered level-1 rows (reported, never asserted)."""
    groups = _groups(records)
    out = ["Targets (filtered, level 1): success ≥ 0.95, collisions ≤ 0.005, intervention rate ≤ 0.10, training "
           "collisions ≥ 50× fewer than the same algorithm unfiltered."]
    for (algo, filt, variant), rs in groups.items():
        if filt in ("off", "—") or "timesteps" not in rs[0] or any("L1/on" not in r["eval"] for r in rs):
            continue
        ev = [r["eval"]["L1/on"] for r in rs]
        succ, coll = np.mean([e["success_rate"] for e in ev]), np.mean([e["collision_rate"] for e in ev])
        inter = np.mean([e["intervention_rate"] for e in ev])
        base = groups.get((algo, "off", "none" + _split_label(variant)[1]))  # unfiltered at the same level
        ratio = "n/a"
        if base:
            off_c = np.mean([r["train_collisions"] for r in base])
            on_c = np.mean([r["train_collisions"] for r in rs])
            ratio = f"{off_c / on_c:.0f}×" if on_c > 0 else f"∞ ({off_c:.0f} vs 0)" if off_c > 0 else "n/a (0 vs 0)"
        s_note = "met" if succ >= 0.95 else f"missed by {0.95 - succ:.2f}"
        c_note = "met" if coll <= 0.005 else f"{coll / 0.005:.0f}× the target"
        i_note = "met" if inter <= 0.10 else f"missed by {inter - 0.10:.3f}"
        out.append(f"- {algo.upper()} {filt} {variant}: success {succ:.2f} ({s_note}), collisions {coll:.3f} "
                   f"({c_note}), intervention rate {inter:.3f} ({i_note}), training collisions {ratio} fewer")
    return out


def _plots(records: Sequence[dict[str, Any]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trained = {k: v for k, v in _groups(records).items() if "curve" in v[0]}
    algos = sorted({k[0] for k in trained})
    if not algos:
        return
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labels = sorted({(k[1], k[2]) for k in trained}, key=lambda fv: (FILTERS.index(fv[0]) if fv[0] in FILTERS
                                                                      else 9, fv[1]))
    colors = {fv: cycle[i % len(cycle)] for i, fv in enumerate(labels)}  # one colour per setting, in every panel
    for fname, keys in (("learning_curves.png", ("return", "success", "collisions", "intervention_rate")),
                        ("intervention_rate.png", ("intervention_rate",))):
        fig, axes = plt.subplots(len(algos), len(keys), figsize=(4.2 * len(keys), 3.2 * len(algos)),
                                 squeeze=False, layout="constrained")
        for row, algo in enumerate(algos):
            for col, key in enumerate(keys):
                ax = axes[row, col]
                for (a, filt, variant), rs in trained.items():
                    if a != algo or (key == "intervention_rate" and filt == "off"):
                        continue
                    grid = np.linspace(0, rs[0]["timesteps"], 100)
                    ys = [np.interp(grid, r["curve"]["timesteps"], r["curve"][key]) for r in rs if r["curve"][key]]
                    if not ys:
                        continue
                    mean, std = np.mean(ys, axis=0), np.std(ys, axis=0)
                    color = colors[(filt, variant)]
                    ax.plot(grid, mean, color=color, label=f"{filt} / {variant}")
                    ax.fill_between(grid, mean - std, mean + std, color=color, alpha=0.15)
                what = "return incl. penalties" if key == "return" else key.replace("_", " ")
                ax.set_title(f"{algo.upper()}: {what} (training episodes, mean ± std over seeds)", fontsize=8)
                ax.set_xlabel("timesteps")
                ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 3))
                ax.grid(alpha=0.3)
            if axes[row, 0].get_legend_handles_labels()[0]:
                axes[row, 0].legend(fontsize=7)
        fig.savefig(out / fname, dpi=100)
        plt.close(fig)


def write_results(out: Path, header: str = "") -> list[dict[str, Any]]:
    """Rebuild ``results.json``, ``results.md`` and the plots from every record in ``out/records``."""
    records = [json.loads(p.read_text()) for p in sorted((Path(out) / "records").glob("*.json"))]
    if not records:
        return []
    slim = [{k: v for k, v in r.items() if k != "curve"} for r in records]  # the curves stay in records/ and the PNGs
    (out / "results.json").write_text(json.dumps({"header": header, "records": slim}, indent=1) + "\n")
    (out / "results.md").write_text(report(records, header) + "\n")
    _plots(records, out)
    return records
