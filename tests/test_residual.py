"""agents.residual: a learner's residual on the nominal controller, through the filter, in training and evaluation."""

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

import cbf_gym  # noqa: F401
from agents.evaluate import main as evaluate_main
from agents.policies import NavigationPolicy
from agents.residual import ResidualAction, residual_kwargs
from agents.train import train
from cbf_gym import SafetyFilter


def _filtered(level=1):
    return SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=level))


def test_zero_residual_is_the_controller_itself_through_the_filter():
    env = ResidualAction(_filtered(), base="clf", scale=0.5)
    ref = _filtered()
    policy = NavigationPolicy(ref)
    for seed in (3, 4):
        obs, _ = env.reset(seed=seed)
        ref_obs, _ = ref.reset(seed=seed)
        done = False
        while not done:
            b = policy.predict(ref_obs)[0]
            np.testing.assert_array_equal(obs[:-2], ref_obs)
            np.testing.assert_array_equal(obs[-2:], b)  # the observation ends with what a = 0 would execute
            obs, r, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
            ref_obs, r_ref, term_ref, trunc_ref, info_ref = ref.step(b)
            assert r == r_ref and (term, trunc) == (term_ref, trunc_ref)
            np.testing.assert_array_equal(info["filter_executed"], info_ref["filter_executed"])
            done = term or trunc


def test_the_residual_is_added_scaled_and_clipped():
    env = ResidualAction(_filtered(), base="clf", scale=0.3)
    obs, _ = env.reset(seed=0)
    b = obs[-2:].copy()
    _, _, _, _, info = env.step(np.array([1.0, -5.0], dtype=np.float32))  # out-of-box residuals are clipped to ±1
    want = np.clip(b + 0.3 * np.array([1.0, -1.0]), -1, 1)
    np.testing.assert_allclose(info["residual_action"], want, atol=1e-7)
    np.testing.assert_array_equal(info["residual_base"], b)
    u_max = np.array([env.unwrapped.params.robot.v_max, env.unwrapped.params.robot.omega_max])
    np.testing.assert_allclose(info["filter_proposed"], want * u_max, atol=1e-6)  # the filter judges the sum
    assert env.observation_space.contains(obs) and env.observation_space.shape == (obs.size,)


def test_bad_options_and_actions_fail_clearly_and_step_nothing():
    for kwargs, msg in (({"base": "pid"}, "base"), ({"scale": 0.0}, "scale"), ({"scale": float("nan")}, "scale"),
                        ({"scale": True}, "scale")):
        with pytest.raises(ValueError, match=msg):
            ResidualAction(_filtered(), **kwargs)
    env = ResidualAction(_filtered())
    env.reset(seed=0)
    t0 = env.unwrapped.safety_state().time
    for bad in (np.array([np.nan, 0.0]), np.zeros(3)):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    assert env.unwrapped.safety_state().time == t0
    assert residual_kwargs({"residual": None}) is None
    assert residual_kwargs({"residual": "clf", "residual_scale": 0.2}) == {"base": "clf", "scale": 0.2}


def test_both_checkers_are_warning_free():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    for make in (lambda: ResidualAction(_filtered()), lambda: ResidualAction(
            SafetyFilter(gym.make("cbf_gym/PaperDynamic-v0")), base="clf-paper")):
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            warnings.filterwarnings("ignore", message=".*is different from the unwrapped version")
            check_env(make(), skip_render_check=True)
            sb3_check_env(make(), warn=True)


@pytest.mark.slow
def test_train_and_evaluate_a_residual_model(tmp_path, capsys):
    out = tmp_path / "res"
    summary = train("ppo", "cbf_gym/UnicycleNav-v0", True, 512, 0, out, n_envs=2, overrides=["n_steps=128"],
                    eval_freq=10**9, eval_episodes=2, progress=False, horizon=0.0, residual="clf",
                    residual_scale=0.25, correction_penalty=0.1, observe_filter=True)
    assert summary["config"]["residual"] == "clf" and summary["config"]["residual_scale"] == 0.25
    model = str(out / "model.zip")
    assert evaluate_main(["--env", "cbf_gym/UnicycleNav-v0", "--policy", model, "--episodes", "2", "--no-progress",
                          "--residual", "clf", "--residual-scale", "0.25", "--json", str(tmp_path / "e.json")]) == 0
    assert json.loads((tmp_path / "e.json").read_text())["config"]["residual"] == {"base": "clf", "scale": 0.25}
    with pytest.raises(SystemExit):
        evaluate_main(["--env", "cbf_gym/UnicycleNav-v0", "--policy", model, "--episodes", "1", "--no-progress"])
    assert "needs --residual here" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--vectorized"):
        train("ppo", "cbf_gym/UnicycleNav-v0", True, 512, 0, tmp_path / "v", residual="clf", vectorized=True)
    with pytest.raises(ValueError, match="--residual"):
        train("ppo", "cbf_gym/UnicycleNav-v0", True, 512, 0, tmp_path / "v", residual="pid")
