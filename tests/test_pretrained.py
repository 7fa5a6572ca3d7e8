"""agents.pretrained (shipped models, manifests, the retrain message) and agents.evaluate's --horizon / pretrained:."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from agents import pretrained
from agents.evaluate import evaluate, main

ENV = "cbf_gym/UnicycleNav-v0"


def test_some_model_ships() -> None:
    assert pretrained.available(), "agents/pretrained/ ships no model (NAME.zip + NAME.manifest.json)"


@pytest.mark.parametrize("name", pretrained.available())
def test_shipped_model_loads_and_evaluates(name: str) -> None:
    info = pretrained.manifest(name)
    env = pretrained.make_env(name, max_episode_steps=40)
    pretrained.check_env(name, env)  # a changed observation layout fails here, saying to retrain
    model = pretrained.load(name)
    assert tuple(model.observation_space.shape) == tuple(info["observation_shape"])
    records = evaluate(env, model, 2, seed=50_000, progress=False)
    env.close()
    assert len(records) == 2 and all(1 <= r.steps <= 40 for r in records)
    assert info["sha256"] == pretrained.sha256(pretrained.model_path(name))
    assert info["command"].startswith("python -m agents.train ")
    assert {"L1/on", "protocol"} <= set(info["evaluation"]) and info["git_commit"]


def _shifted(name: str) -> Any:
    real = pretrained.manifest

    def fake(n: str) -> dict[str, Any]:
        data = real(n)
        data["observation_shape"] = [data["observation_shape"][0] + 1]
        return data

    return fake


@pytest.mark.parametrize("name", pretrained.available()[:1])
def test_changed_observation_layout_says_retrain(name: str, monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    env = pretrained.make_env(name)
    monkeypatch.setattr(pretrained, "manifest", _shifted(name))
    with pytest.raises(pretrained.ObservationLayoutError, match=f"--retrain {name}"):
        pretrained.check_env(name, env)
    env.close()
    with pytest.raises(SystemExit):
        main(["--env", ENV, "--policy", f"pretrained:{name}", "--episodes", "1", "--no-progress"])
    assert "Retrain it: python -m agents.pretrained --retrain" in capsys.readouterr().err


@pytest.mark.parametrize("name", pretrained.available()[:1])
def test_evaluate_cli_pretrained(name: str, tmp_path: Path) -> None:
    out = tmp_path / "eval.json"
    assert main(["--env", ENV, "--policy", f"pretrained:{name}", "--episodes", "1", "--no-progress",
                 "--env-kwargs", "max_episode_steps=30", "level=1", "--json", str(out)]) == 0
    config = json.loads(out.read_text())["config"]
    assert config["residual"] == pretrained.env_args(name)["residual"]
    assert config["observe_filter"] == bool(pretrained.manifest(name)["config"].get("observe_filter"))


def test_unknown_pretrained_name(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--env", ENV, "--policy", "pretrained:nope", "--episodes", "1", "--no-progress"])
    assert "no pretrained model 'nope'" in capsys.readouterr().err


def test_package_and_sha256(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from stable_baselines3 import PPO

    import agents.pretrained.__main__ as cli
    from agents.factory import make_env

    monkeypatch.setattr(pretrained, "DIR", tmp_path)
    monkeypatch.setattr(cli, "DIR", tmp_path)
    run = tmp_path / "run"
    run.mkdir()
    env = make_env(ENV, filtered=False)
    PPO("MlpPolicy", env, n_steps=32, batch_size=32, device="cpu", policy_kwargs={"net_arch": [8]}).save(
        run / "model.zip")
    config = {"algo": "ppo", "env": ENV, "filter": False, "horizon": None, "env_kwargs": {"level": 1}}
    (run / "config.yaml").write_text(yaml.safe_dump(config))
    record = {"eval": {"L1/on": {"success_rate": 0.5}}, "eval_protocol": {"episodes": 2, "seed": 7, "levels": [1]},
              "train_collisions": 3.0}
    with pytest.raises(ValueError, match="--command"):
        cli.package("tiny", run, record, "train it")
    cli.package("tiny", run, record, "python -m agents.train --algo ppo", git_commit="abc", git_dirty=[])
    assert pretrained.available() == ["tiny"]
    info = pretrained.manifest("tiny")
    assert info["observation_shape"] == list(env.observation_space.shape) and info["training"]["train_collisions"] == 3
    assert pretrained.load("tiny").observation_space.shape == env.observation_space.shape
    (tmp_path / "tiny.zip").write_bytes((tmp_path / "tiny.zip").read_bytes() + b"x")
    with pytest.raises(ValueError, match="sha256"):
        pretrained.load("tiny")
    env.close()


def test_evaluate_horizon(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = ["--env", ENV, "--policy", "clf", "--episodes", "1", "--no-progress", "--env-kwargs", "max_episode_steps=20"]
    for horizon in ("0", "1.5"):
        out = tmp_path / f"h{horizon}.json"
        assert main([*base, "--horizon", horizon, "--json", str(out)]) == 0
        assert json.loads(out.read_text())["config"]["horizon_s"] == float(horizon)
    for bad, needle in ((["--horizon", "-1"], "--horizon must be >= 0"),
                        (["--horizon", "1", "--filter", "off"], "--horizon needs the filter")):
        with pytest.raises(SystemExit):
            main([*base, *bad])
        assert needle in capsys.readouterr().err
