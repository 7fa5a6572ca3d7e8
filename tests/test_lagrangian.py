"""agents.lagrangian: the multiplier's updates, the shaped reward, the plain algorithm at d = inf, the CLI."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import yaml

from agents.lagrangian import (
    LagrangianCallback,
    LagrangianVecEnv,
    parse_constraint,
    step_cost,
)


class FakeLogger:
    """Keeps the last value recorded per key."""

    def __init__(self) -> None:
        self.values: dict[str, float] = {}

    def record(self, key: str, value: Any, exclude: Any = None) -> None:
        self.values[key] = value


class FakeEnv:
    """Hands the callback a fixed list of episode costs per rollout."""

    num_envs = 4

    def __init__(self, costs: list[float]) -> None:
        self.lam = 0.0
        self.costs = costs

    def pop_episode_costs(self) -> list[float]:
        return list(self.costs)


def _callback(costs: list[float], limit: float, lr: float = 0.5, **kwargs: Any) -> tuple[Any, Any, Any]:
    env = FakeEnv(costs)
    model = SimpleNamespace(logger=FakeLogger(), num_timesteps=0, n_steps=256)
    cb = LagrangianCallback(env, limit, lr, **kwargs)  # type: ignore[arg-type]
    cb.init_callback(model)  # type: ignore[arg-type]
    return cb, env, model


def _rollouts(cb: Any, model: Any, n: int) -> list[float]:
    lams = []
    for _ in range(n):
        model.num_timesteps += 1024
        cb.on_rollout_end()
        lams.append(cb.lam)
    return lams


def test_lambda_rises_above_the_limit_and_falls_to_zero_below() -> None:
    cb, env, model = _callback([0.3, 0.5], limit=0.1)  # mean 0.4 > 0.1
    assert cb.update_every == 1024  # PPO: n_steps · n_envs
    lams = _rollouts(cb, model, 5)
    assert np.all(np.diff(lams) > 0)
    assert lams[-1] == pytest.approx(5 * 0.5 * 0.3)
    assert model.logger.values["lagrangian/lambda"] == lams[-1]
    assert model.logger.values["lagrangian/episode_cost"] == pytest.approx(0.4)
    env.costs = [0.0, 0.02]  # below the limit
    lams = _rollouts(cb, model, 30)
    assert np.all(np.diff(lams) <= 0) and lams[0] < 0.75
    assert lams[-1] == 0.0  # projected: never negative
    assert len(cb.history) == 35 and cb.history[-1]["lambda"] == 0.0


def test_no_episodes_no_update_and_off_policy_interval() -> None:
    cb, _env, model = _callback([], limit=0.0)
    _rollouts(cb, model, 3)
    assert cb.lam == 0.0 and not cb.history
    off = SimpleNamespace(logger=FakeLogger(), num_timesteps=0)  # no n_steps: SAC/TD3
    cb = LagrangianCallback(FakeEnv([1.0]), 0.0, 0.5, update_every=None)  # type: ignore[arg-type]
    cb.init_callback(off)  # type: ignore[arg-type]
    assert cb.update_every == 4096
    for _ in range(4095):
        off.num_timesteps += 1
        cb.on_rollout_end()
    assert cb.lam == 0.0
    off.num_timesteps += 1
    cb.on_rollout_end()
    assert cb.lam == pytest.approx(0.5) and cb.history[0]["episodes"] == 4096  # every pending episode


@pytest.mark.parametrize("algo", ["SAC", "TD3"])
def test_real_off_policy_models_update_every_4096_steps(algo: str) -> None:
    # SB3's off-policy models have n_steps == 1 (the n-step return): that must not make λ update every episode
    import stable_baselines3 as sb3

    model = getattr(sb3, algo)("MlpPolicy", gym.make("Pendulum-v1"), policy_kwargs={"net_arch": [4]}, device="cpu")
    assert model.n_steps == 1
    cb = LagrangianCallback(FakeEnv([1.0]), 0.0, 0.5, update_every=None)  # type: ignore[arg-type]
    cb.init_callback(model)
    assert cb.update_every == 4096


def test_warmup_holds_lambda_at_zero_then_dual_ascent_starts_from_zero() -> None:
    cb, _env, model = _callback([0.4], limit=0.1, lr=0.5, warmup=3000)
    lams = _rollouts(cb, model, 5)  # updates at 1024, 2048 (warm-up), 3072, 4096, 5120
    assert lams[:2] == [0.0, 0.0]
    assert lams[2:] == pytest.approx([0.15, 0.30, 0.45])  # as if the run had started at 3072
    assert [r["episode_cost"] for r in cb.history] == pytest.approx([0.4] * 5)  # the cost is recorded throughout
    assert [r["lambda"] for r in cb.history[:2]] == [0.0, 0.0]
    for bad, exc in ((-1, ValueError), (1.5, TypeError), (True, TypeError)):
        with pytest.raises(exc, match="warmup"):
            LagrangianCallback(FakeEnv([]), 0.1, 0.5, warmup=bad)  # type: ignore[arg-type]


def test_pid_terms_and_infinite_limit() -> None:
    cb, _, model = _callback([0.4], limit=0.1, lr=0.5, kp=1.0, kd=2.0)
    assert cb.update([0.4]) == pytest.approx(0.3 + 0.15)  # kp·e + I (no derivative on the first update)
    assert cb.update([0.6]) == pytest.approx(0.5 + 0.4 + 2.0 * 0.2)
    cb, _, model = _callback([1e9], limit=math.inf)
    _rollouts(cb, model, 3)
    assert cb.lam == 0.0


class _InfoEnv(gym.Env[np.ndarray, np.ndarray]):
    """Reward 1 every step, an intervention on odd steps, correction 0.5, a collision on step 3, 4-step episodes."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, dtype=np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self.t += 1
        info = {"filter_intervened": self.t % 2 == 1, "filter_correction": 0.5, "cost": float(self.t == 3)}
        return np.zeros(1, dtype=np.float32), 1.0, False, self.t == 4, info


@pytest.mark.parametrize(("signal", "episode_cost"), [("intervention", 0.5), ("correction", 0.5),
                                                      ("collision", 1.0)])
def test_wrapper_shapes_the_reward_and_reports_episode_costs(signal: str, episode_cost: float) -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = LagrangianVecEnv(DummyVecEnv([_InfoEnv, _InfoEnv]), signal)
    venv.reset()
    venv.lam = 3.0
    rewards = []
    for _ in range(4):
        _, rew, dones, infos = venv.step(np.zeros((2, 1), dtype=np.float32))
        rewards.append(rew[0])
        assert infos[0]["lagrangian_cost"] == step_cost(signal, {k: v for k, v in infos[0].items()})
    assert dones.all() and infos[0]["episode_lagrangian_cost"] == pytest.approx(episode_cost)
    assert venv.pop_episode_costs() == pytest.approx([episode_cost] * 2) and venv.pop_episode_costs() == []
    costs = {"intervention": [1, 0, 1, 0], "correction": [0.5] * 4, "collision": [0, 0, 1, 0]}[signal]
    assert rewards == pytest.approx([(1.0 - 3.0 * c) / 4.0 for c in costs])
    venv.scale, venv.lam = False, 2.0
    _, rew, _, _ = venv.step(np.zeros((2, 1), dtype=np.float32))
    assert rew[0] == pytest.approx(1.0 - 2.0 * costs[0])


def _ppo_actions(constraint: str | None, filtered: bool) -> tuple[np.ndarray, list[np.ndarray]]:
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList
    from stable_baselines3.common.env_util import make_vec_env

    from agents.factory import env_factory

    class Record(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.actions: list[np.ndarray] = []

        def _on_step(self) -> bool:
            self.actions.append(np.array(self.locals["actions"]))
            return True

    kwargs = {"horizon": 0.0} if filtered else None
    venv = make_vec_env(env_factory("cbf_gym/UnicycleNav-v0", filtered=filtered, filter_kwargs=kwargs), n_envs=2,
                        seed=3)
    record = Record()
    callbacks: list[BaseCallback] = [record]
    if constraint is not None:
        c = parse_constraint(constraint)
        venv = LagrangianVecEnv(venv, c.signal)
        callbacks.append(LagrangianCallback(venv, c.limit, 0.5))
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=2, seed=3, device="cpu",
                policy_kwargs={"net_arch": [16]})
    model.learn(128, callback=CallbackList(callbacks))
    venv.close()
    return np.concatenate(record.actions), [p.detach().numpy().copy() for p in model.policy.parameters()]


@pytest.mark.parametrize(("constraint", "filtered"), [("collision:inf", False), ("intervention:inf", True)])
def test_infinite_limit_is_plain_ppo_step_for_step(constraint: str, filtered: bool) -> None:
    plain_actions, plain_params = _ppo_actions(None, filtered)
    actions, params = _ppo_actions(constraint, filtered)
    np.testing.assert_array_equal(actions, plain_actions)
    for a, b in zip(params, plain_params, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(("argv", "needle"), [
    (["--constraint", "intervention:-1"], "--constraint"),
    (["--constraint", "foo:0.1"], "--constraint"),
    (["--constraint", "intervention"], "--constraint"),
    (["--constraint", "intervention:abc"], "--constraint"),
    (["--constraint", "intervention:nan"], "--constraint"),
    (["--constraint", "intervention:1.5"], "--constraint"),
    (["--constraint", "collision:0.1", "--lagrangian-lr", "0"], "--lagrangian-lr"),
    (["--lagrangian-lr", "0.1"], "--lagrangian-lr needs --constraint"),
    (["--constraint", "collision:0.1", "--lagrangian-warmup", "-5"], "--lagrangian-warmup"),
    (["--lagrangian-warmup", "100"], "--lagrangian-warmup needs --constraint"),
])
def test_bad_specs_fail_naming_the_flag(argv: list[str], needle: str, tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    from agents.train import main

    with pytest.raises(SystemExit) as exc:
        main(["--algo", "ppo", "--env", "cbf_gym/UnicycleNav-v0", "--filter", "on", "--timesteps", "100",
              "--out", str(tmp_path / "run"), *argv])
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # rejected before anything is built


def test_filter_signals_need_the_filter(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from agents.train import main

    with pytest.raises(SystemExit):
        main(["--algo", "sac", "--env", "cbf_gym/UnicycleNav-v0", "--filter", "off", "--timesteps", "100",
              "--out", str(tmp_path / "run"), "--constraint", "correction:0.05"])
    assert "needs the filter (--filter on)" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize(("algo", "constraint", "filt"), [("ppo", "intervention:0.10", "on"),
                                                          ("sac", "collision:0", "off"),
                                                          ("td3", "correction:0.05", "on")])
def test_train_records_the_constraint(algo: str, constraint: str, filt: str, tmp_path: Path) -> None:
    from agents.collect import _tags
    from agents.train import main

    out = tmp_path / algo
    hp = ["--set", "n_steps=64", "--set", "batch_size=64"] if algo == "ppo" else ["--set", "learning_starts=32"]
    horizon = ["--horizon", "0"] if filt == "on" else []
    assert main(["--algo", algo, "--env", "cbf_gym/UnicycleNav-v0", "--filter", filt, "--timesteps", "128",
                 "--out", str(out), "--constraint", constraint, "--lagrangian-lr", "0.2", "--eval-episodes", "1",
                 "--lagrangian-warmup", "64",
                 "--eval-freq", "1000000", "--no-progress", "--n-envs", "2", *horizon, *hp]) == 0
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert config["constraint"] == constraint and config["lagrangian_lr"] == 0.2
    assert config["lagrangian_warmup"] == 64
    signal, _, limit = constraint.partition(":")
    assert f"constraint({signal}<={limit},lr=0.2,warmup=64)" in _tags(config)["variant"]  # non-defaults named
    summary = yaml.safe_load((out / "summary.json").read_text())
    assert summary["lagrangian_lambda_final"] >= 0.0
    assert (out / "lagrangian.csv").is_file()
    if algo == "ppo":  # SB3 dumps off-policy logs every 4 episodes: none end in 128 steps
        assert "lagrangian/lambda" in (out / "progress.csv").read_text().splitlines()[0]
