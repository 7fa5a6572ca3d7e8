"""agents.sweep: a 2-trial sweep on local Ray writes the results table; a rerun resumes; configs are checked."""

import json

import pytest
import yaml

from agents.lagrangian import DEFAULT_LR
from agents.sweep import describe_signals, grid_trials, load_config, main

CONFIG = {
    "name": "tiny",
    "grid": {
        "base": {"algo": "ppo", "env_id": "cbf_gym/UnicycleNav-v0", "filtered": True, "horizon": 0.0, "timesteps": 256,
                 "n_envs": 1,
                 "env_kwargs": {"level": 1, "max_episode_steps": 40}, "overrides": ["n_steps=128", "batch_size=64"]},
        "axes": {"correction_penalty": [0.0, 0.5], "seed": [0]},
    },
    "evaluation": {"eval_episodes": 2, "eval_seed": 50_000, "eval_levels": [1]},
}


@pytest.mark.slow
def test_two_trial_sweep_on_local_ray_writes_the_table_and_resumes(tmp_path, capsys):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(CONFIG))
    out = tmp_path / "out"
    assert main(["--config", str(cfg), "--out", str(out), "--num-cpus", "2", "--max-concurrent", "2"]) == 0
    records = sorted((out / "records").glob("*.json"))
    assert [p.stem for p in records] == ["ppo_one-step_correction-k-0.5-_s0", "ppo_one-step_none_s0"]
    for p in records:
        rec = json.loads(p.read_text())
        assert set(rec["eval"]) == {"L1/on", "L1/off"} and rec["timesteps"] == 256
        assert rec["train_kwargs"]["correction_penalty"] in (0.0, 0.5)
    table = (out / "results.md").read_text()
    assert "| PPO | one-step | none,train_level=1 | 256 | 1 | L1 |" in table
    assert "| PPO | one-step | correction(k=0.5),train_level=1 | 256 | 1 | L1 |" in table
    assert json.loads((out / "results.json").read_text())["records"]
    assert (out / "learning_curves.png").stat().st_size > 1000
    # the same command again resumes the finished Ray experiment: nothing is retrained
    stamps = [p.stat().st_mtime_ns for p in records]
    capsys.readouterr()
    assert main(["--config", str(cfg), "--out", str(out), "--num-cpus", "1"]) == 0
    assert "resuming" in capsys.readouterr().out
    assert [p.stat().st_mtime_ns for p in records] == stamps


def test_grid_trials_skip_rejected_combinations():
    trials, skipped = grid_trials({"algo": "ppo", "env_id": "cbf_gym/UnicycleNav-v0", "timesteps": 10},
                                  {"filtered": [True, False], "observe_filter": [False, True]})
    assert len(trials) == 3 and len(skipped) == 1 and "need the filter" in skipped[0]
    assert [t["tags"]["variant"] for t in trials] == ["none,train_level=1", "observe,train_level=1",
                                                      "none,train_level=1"]  # no level given: the env's default
    assert [t["name"] for t in trials] == ["ppo_horizon_none_s0", "ppo_horizon_observe_s0", "ppo_off_none_s0"]
    assert {t["tags"]["filter"] for t in trials} == {"horizon", "off"}  # no horizon given: the default layer
    with pytest.raises(ValueError, match="non-empty list"):
        grid_trials({"algo": "ppo"}, {"seed": 3})


def test_grid_labels_name_the_training_level_of_the_base_or_the_axis():
    base = {"algo": "ppo", "env_id": "cbf_gym/UnicycleNav-v0", "filtered": False, "timesteps": 10,
            "env_kwargs": {"level": 2}}
    trials, _ = grid_trials(base, {"seed": [0]})
    assert [(t["tags"]["variant"], t["tags"]["train_level"]) for t in trials] == [("none,train_level=2", 2)]
    trials, _ = grid_trials(base, {"train_level": [1, 3]})  # the axis overrides the base's level, labelled once
    assert [(t["tags"]["variant"], t["tags"]["train_level"]) for t in trials] == [
        ("none,train_level=1", 1), ("none,train_level=3", 3)]


def test_config_errors_are_clear(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        load_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\ntrials: []\n")
    with pytest.raises(ValueError, match="unknown keys"):
        load_config(bad)
    bad.write_text("name: x\n")
    with pytest.raises(ValueError, match="'experiment' or a 'grid'"):
        load_config(bad)


def test_shipped_sweep_configs_load_and_expand():
    from pathlib import Path

    from agents.experiment import build_trials

    paths = sorted((Path(__file__).parents[1] / "agents" / "configs" / "sweeps").glob("*.yaml"))
    assert paths
    for path in paths:
        cfg = load_config(path)
        n = 0
        if "experiment" in cfg:
            exp = dict(cfg["experiment"])
            if isinstance(exp.get("timesteps"), int):
                exp["timesteps"] = dict.fromkeys(exp.get("algos", ["ppo"]), exp["timesteps"])
            n += len(build_trials(**exp)[0])
        if "grid" in cfg:
            n += len(grid_trials(cfg["grid"].get("base", {}), cfg["grid"].get("axes", {}))[0])
        assert n > 0, path


def test_a_grid_without_horizon_is_labelled_and_evaluated_as_the_filters_default_layer(monkeypatch, tmp_path):
    import agents.trials as experiment

    base = {"algo": "ppo", "env_id": "cbf_gym/UnicycleNav-v0", "filtered": True, "timesteps": 10}
    trials, _ = grid_trials(base, {"horizon": [None, 0.0, 2.0], "seed": [0]})
    assert [t["tags"]["filter"] for t in trials] == ["horizon", "one-step", "horizon"]
    seen = []
    monkeypatch.setattr(experiment, "train", lambda **kw: {k: 0.0 for k in (
        "train_steps", "train_episodes", "train_collisions", "train_collisions_with_all_qps_feasible",
        "train_infeasible_steps", "train_intervention_rate", "wall_time_s", "steps_per_s")})
    monkeypatch.setattr(experiment, "_evaluate", lambda *a: seen.append((a[2], a[7])) or {})
    for trial in trials:
        experiment.run_trial(trial, tmp_path, eval_episodes=1, eval_levels=(1,))
    # evaluated through the filter it was trained with ({} = the default horizon layer), on and off
    assert seen == [(True, {}), (False, {}), (True, {"horizon": 0.0}), (False, {"horizon": 0.0}),
                    (True, {"horizon": 2.0}), (False, {"horizon": 2.0})]


def test_issue19_full_grid_expands_to_90_labelled_trials():
    from collections import Counter
    from pathlib import Path

    cfg = load_config(Path(__file__).parents[1] / "agents" / "configs" / "sweeps" / "issue19_full.yaml")
    trials, skipped = grid_trials(cfg["grid"]["base"], cfg["grid"]["axes"])
    assert len(trials) == 3 * 5 * 3 * 2 and not skipped
    assert len({t["name"] for t in trials}) == 90  # one run folder each
    rows = Counter((t["tags"]["algo"], t["tags"]["filter"], t["tags"]["variant"]) for t in trials)
    assert len(rows) == 3 * 5 * 2 and set(rows.values()) == {3}  # a table row per algo x setting x level, 3 seeds
    variants = {v for _a, _f, v in rows}
    assert variants == {f"{v},train_level={n}" for n in (1, 2) for v in (
        "none", "constraint(collision<=0.05)", "constraint(intervention<=0.10)+observe",
        "residual(clf,0.5)+constraint(intervention<=0.10)+observe")}
    assert {(f, v.rsplit(",", 1)[0]) for _a, f, v in rows} == {
        ("off", "none"), ("off", "constraint(collision<=0.05)"), ("horizon", "none"),
        ("horizon", "constraint(intervention<=0.10)+observe"),
        ("horizon", "residual(clf,0.5)+constraint(intervention<=0.10)+observe")}
    for t in trials:
        kw = t["train"]
        assert kw["env_kwargs"] == {"level": int(t["tags"]["variant"][-1])} and "train_level" not in kw
        assert kw["n_envs"] == (4 if kw["algo"] == "ppo" else 1) and "learner" not in kw and "setting" not in kw


def test_bundle_axes_are_checked():
    base = {"algo": "ppo", "env_id": "cbf_gym/UnicycleNav-v0", "timesteps": 10}
    with pytest.raises(ValueError, match="'setting' is not a keyword"):
        grid_trials(base, {"setting": [1, 2]})
    with pytest.raises(ValueError, match=r"'setting': \['filter'\] are not keywords"):
        grid_trials(base, {"setting": [{"filter": True}]})
    trials, skipped = grid_trials(base, {"setting": [{"filtered": False, "observe_filter": True}, {"filtered": True}]})
    assert len(trials) == 1 and "need the filter" in skipped[0] and trials[0]["train"]["filtered"] is True


def test_labels_name_a_non_default_multiplier_step_and_warm_up_and_keep_the_default_label():
    base = {"constraint": "intervention:0.07", "observe_filter": True}
    assert describe_signals(base) == "constraint(intervention<=0.07)+observe"
    assert describe_signals({**base, "lagrangian_lr": DEFAULT_LR, "lagrangian_warmup": 0}) == \
        "constraint(intervention<=0.07)+observe"  # a config that records the defaults: the earlier label
    assert describe_signals({**base, "lagrangian_lr": 0.5}) == "constraint(intervention<=0.07,lr=0.5)+observe"
    assert describe_signals({**base, "lagrangian_lr": 0.5, "lagrangian_warmup": 75000}) == \
        "constraint(intervention<=0.07,lr=0.5,warmup=75000)+observe"
    # two grid points that differ only in the step get two labels and two run folders (before, one of each: their
    # records were pooled and the second run wrote into the first one's folder)
    trials, _ = grid_trials({"algo": "sac", "timesteps": 128, "filtered": True, **base}, {"lagrangian_lr": [0.1, 0.5]})
    assert len({t["tags"]["variant"] for t in trials}) == 2 and len({t["name"] for t in trials}) == 2
