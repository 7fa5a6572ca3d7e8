"""agents.collect: finished runs evaluated with the experiment's protocol, grouped over seeds."""

import json

import pytest

from agents.collect import main, record_from_run
from agents.train import train


@pytest.mark.slow
def test_collect_groups_seeds_labels_signals_and_keeps_finished_records(tmp_path, capsys):
    common = dict(timesteps=256, n_envs=1, overrides=["n_steps=128", "batch_size=64"], eval_freq=10**9,
                  eval_episodes=1, progress=False, env_kwargs={"level": 1, "max_episode_steps": 40})
    runs = []
    for seed in (0, 1):
        runs.append(tmp_path / f"sig_s{seed}")
        train("ppo", "cbf_gym/UnicycleNav-v0", True, seed=seed, out=runs[-1], horizon=0.0, correction_penalty=0.2,
              observe_filter=True, penalty_ramp=(0.0, 0.5), **common)
    runs.append(tmp_path / "off_s0")
    train("ppo", "cbf_gym/UnicycleNav-v0", False, seed=0, out=runs[-1], **common)
    out = tmp_path / "table"
    assert main([*map(str, runs), "--out", str(out), "--eval-episodes", "2", "--eval-levels", "1"]) == 0
    text = (out / "results.md").read_text()
    assert "| PPO | one-step | correction(k=0.2)+ramp(0-0.5)+observe,max_episode_steps=40 | 256 | 2 | L1 |" in text
    assert "| PPO | off | none,max_episode_steps=40 | 256 | 1 | L1 |" in text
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
