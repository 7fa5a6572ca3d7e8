"""agents.collect: finished runs evaluated with the experiment's protocol, grouped over seeds."""

import json

import pytest

from agents.collect import _tags, main, record_from_run
from agents.train import train
from agents.trials import report


@pytest.mark.slow
def test_collect_groups_seeds_labels_signals_and_keeps_finished_records(tmp_path, capsys):
    common = dict(timesteps=256, n_envs=1, overrides=["n_steps=128", "batch_size=64"], eval_freq=10**9,
                  eval_episodes=1, progress=False, env_kwargs={"level": 1, "max_episode_steps": 40})
    runs = []
    for seed in (0, 1):
        runs.append(tmp_path / f"sig_s{seed}")
        train("ppo", "cbf_gym/UnicycleNav-v0", True, seed=seed, out=runs[-1], horizon=0.0, correction_penalty=0.2,
              observe_filter=True, penalty_ramp=(0.0, 0.5), **common)
    runs.append(tmp_path / "off_l2_s0")  # trained on level 2
    train("ppo", "cbf_gym/UnicycleNav-v0", False, seed=0, out=runs[-1], **{**common, "env_kwargs": {
        "level": 2, "max_episode_steps": 40}})
    out = tmp_path / "table"
    assert main([*map(str, runs), "--out", str(out), "--eval-episodes", "2", "--eval-levels", "1"]) == 0
    text = (out / "results.md").read_text()
    assert ("| PPO | one-step | correction(k=0.2)+ramp(0-0.5)+observe,max_episode_steps=40,train_level=1 | 256 | 2 "
            "| L1 |") in text
    assert "| PPO | off | none,max_episode_steps=40,train_level=2 | 256 | 1 | L1 |" in text
    level2 = json.loads((out / "records" / "off_l2_s0.json").read_text())
    assert level2["train_level"] == 2 and level2["variant"].endswith(",train_level=2")
    assert text in capsys.readouterr().out
    record = json.loads((out / "records" / "sig_s0.json").read_text())
    assert set(record["eval"]) == {"L1/on", "L1/off"} and record["eval_protocol"]["episodes"] == 2
    summary = json.loads((runs[0] / "summary.json").read_text())  # collect copies the run's own count
    assert record["train_collisions"] == summary["train_collisions"] <= record["train_episodes"]
    assert record["train_collisions"] == int(record["train_collisions"]) and record["curve"]["timesteps"]
    before = (out / "records" / "sig_s0.json").stat().st_mtime_ns
    assert main([str(runs[0]), "--out", str(out), "--eval-episodes", "2", "--eval-levels", "1"]) == 0
    assert (out / "records" / "sig_s0.json").stat().st_mtime_ns == before  # not evaluated again


def test_an_unfinished_run_is_refused_by_name(tmp_path):
    (tmp_path / "config.yaml").write_text("algo: ppo\n")
    with pytest.raises(ValueError, match=r"summary\.json, model\.zip"):
        record_from_run(tmp_path)
    with pytest.raises(SystemExit):
        main([str(tmp_path), "--out", str(tmp_path / "o"), "--eval-episodes", "0"])


def test_a_config_without_a_level_is_labelled_with_the_envs_default_level_1():
    base = {"algo": "sac", "filter": True, "seed": 2, "constraint": "intervention:0.10", "observe_filter": True}
    for env_kwargs in ({}, None, {"level": None}):  # old runs wrote no level when they trained on the default
        tags = _tags({**base, "env_kwargs": env_kwargs})
        assert tags["variant"] == "constraint(intervention<=0.10)+observe,train_level=1" and tags["train_level"] == 1
    assert _tags(base)["train_level"] == 1  # no env_kwargs key at all
    tags = _tags({**base, "env_kwargs": {"level": 2, "n_obstacles": 3}})
    assert tags["variant"] == "constraint(intervention<=0.10)+observe,n_obstacles=3,train_level=2"
    with pytest.raises(ValueError, match="--env-kwargs level=N"):
        _tags({**base, "env_kwargs": {"level": 1.5}})


def test_the_training_collision_ratio_compares_runs_of_the_same_training_level():
    def record(filt, variant, collisions):
        ev = {"success_rate": 1.0, "collision_rate": 0.0, "intervention_rate": 0.1}
        return {"name": f"{filt}{variant}", "algo": "ppo", "filter": filt, "variant": variant, "seed": 0,
                "timesteps": 10, "eval": {"L1/on": ev, "L1/off": ev}, "train_collisions": collisions,
                "train_collisions_with_all_qps_feasible": 0, "train_intervention_rate": 0.1}

    text = report([record("off", "none,train_level=1", 100), record("off", "none,train_level=2", 300),
                   record("horizon", "residual(clf,0.5)+observe,train_level=2", 3)])
    assert "- PPO horizon residual(clf,0.5)+observe,train_level=2: " in text
    assert "training collisions 100× fewer" in text  # 300 / 3 at level 2, not 100 / 3 from level 1
