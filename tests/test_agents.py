"""agents: policies, the env factory order, short SB3 training runs, evaluation and CLI errors."""

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from agents.evaluate import main as evaluate_main
from agents.factory import MONITOR_KEYS, EpisodeCost, make_env
from agents.policies import CLFPolicy, RandomPolicy, ZeroPolicy
from agents.train import load_hyperparameters, train
from cbf_gym import SafetyFilter


def test_policies_have_the_sb3_predict_signature():
    env = make_env("cbf_gym/PaperStatic-v0", filtered=True)
    obs, _ = env.reset(seed=0)
    for policy in (CLFPolicy(env), RandomPolicy(env.action_space, seed=0), ZeroPolicy(env.action_space)):
        action, state = policy.predict(obs, state=None, episode_start=None, deterministic=True)
        assert state is None and action.shape == (2,) and env.action_space.contains(action.astype(np.float32))
    with pytest.raises(TypeError, match="safety_state"):
        CLFPolicy(gym.make("Pendulum-v1"))


def test_clf_policy_uses_the_executed_previous_action():
    env = make_env("cbf_gym/PaperStatic-v0", filtered=True)
    env.reset(seed=0)
    policy = CLFPolicy(env)
    for _ in range(30):
        action, _ = policy.predict(None)
        env.step(action)
    s = env.unwrapped.safety_state()
    # The QP the policy just solved tracked the executed action (the filter may have changed it).
    policy.predict(None)
    np.testing.assert_allclose(policy.controller.last_problem.q[:2],
                               -2 * policy.params.controller.Q @ s.previous_action)


def test_factory_order_monitor_sees_the_filters_episode_keys():
    from stable_baselines3.common.monitor import Monitor

    env = make_env("cbf_gym/PaperStatic-v0", filtered=True, monitor=True, env_kwargs={"max_episode_steps": 20})
    assert isinstance(env, Monitor)
    assert isinstance(env.env, EpisodeCost) and isinstance(env.env.env, SafetyFilter)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, info = env.step(np.array([1.0, 0.0], dtype=np.float32))
        done = term or trunc
    for key in MONITOR_KEYS:
        assert key in info, key
    assert "episode" in info


def test_unfiltered_env_reports_zero_filter_totals():
    env = make_env("cbf_gym/PaperStatic-v0", filtered=False, env_kwargs={"max_episode_steps": 5})
    env.reset(seed=0)
    for _ in range(5):
        *_, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["filter_episode_interventions"] == 0.0 and "episode_cost" in info


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_short_training_run_logs_safety_metrics_and_saves(tmp_path, algo):
    overrides = ["learning_starts=100", "batch_size=64"] if algo != "ppo" else ["n_steps=256", "batch_size=64"]
    out = tmp_path / algo
    summary = train(algo, "cbf_gym/UnicycleNav-v0", filtered=True, timesteps=1024 if algo == "ppo" else 600,
                    seed=0, out=out, overrides=overrides, eval_freq=500, eval_episodes=2, progress=False,
                    env_kwargs={"max_episode_steps": 100})
    for name in ("model.zip", "config.yaml", "summary.json", "episodes.csv", "progress.csv"):
        assert (out / name).is_file(), name
    assert list((out / "monitor").glob("*.monitor.csv"))
    assert list(out.glob("events.out.tfevents.*"))  # TensorBoard
    progress = (out / "progress.csv").read_text().splitlines()[0]
    assert "safety/intervention_rate_total" in progress and "safety/collisions_total" in progress
    monitor_header = next((out / "monitor").glob("*.monitor.csv")).read_text().splitlines()[1]
    assert "filter_episode_intervention_rate" in monitor_header and "episode_cost" in monitor_header
    assert summary["train_steps"] >= 600 and 0.0 <= summary["train_intervention_rate"] <= 1.0
    # evaluate reads the saved model
    result = tmp_path / f"{algo}.json"
    assert evaluate_main(["--env", "cbf_gym/UnicycleNav-v0", "--policy", str(out / "model.zip"), "--episodes", "2",
                          "--json", str(result), "--no-progress"]) == 0
    data = json.loads(result.read_text())
    assert data["config"]["policy"].endswith("model.zip")


def test_training_is_reproducible_from_its_seed(tmp_path):
    runs = []
    for name in ("a", "b"):
        train("ppo", "cbf_gym/UnicycleNav-v0", filtered=True, timesteps=512, seed=3, out=tmp_path / name,
              overrides=["n_steps=256", "batch_size=64"], eval_freq=10**9, eval_episodes=1, progress=False,
              env_kwargs={"max_episode_steps": 60})
        runs.append((tmp_path / name / "episodes.csv").read_text())
    assert runs[0] == runs[1]


def test_evaluate_cli_json_and_csv(tmp_path, capsys):
    j, c = tmp_path / "r.json", tmp_path / "r.csv"
    assert evaluate_main(["--env", "cbf_gym/PaperDynamic-v0", "--policy", "clf", "--episodes", "1", "--filter", "on",
                          "--json", str(j), "--csv", str(c), "--no-progress"]) == 0
    data = json.loads(j.read_text())
    for key in ("success_rate", "collision_rate", "cost_per_episode", "intervention_rate", "mean_correction",
                "infeasible_steps", "mean_time_to_goal", "min_clearance", "solve_time_median_us",
                "solve_time_p99_us", "config"):
        assert key in data
    assert data["success_rate"] == 1.0 and data["collision_rate"] == 0.0
    assert c.read_text().splitlines()[0].startswith("seed,")
    assert "success_rate" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["-m", "agents.train", "--algo", "dqn", "--env", "cbf_gym/UnicycleNav-v0", "--filter", "on",
          "--timesteps", "10", "--out", "X"], "--algo"),
        (["-m", "agents.train", "--algo", "ppo", "--env", "cbf_gym/Nope-v0", "--filter", "on",
          "--timesteps", "10", "--out", "X"], "unknown env id"),
        (["-m", "agents.train", "--algo", "ppo", "--env", "cbf_gym/UnicycleNav-v0", "--filter", "on",
          "--timesteps", "-5", "--out", "X"], "--timesteps"),
        (["-m", "agents.evaluate", "--env", "cbf_gym/UnicycleNav-v0", "--policy", "nonsense", "--episodes", "1"],
         "--policy"),
        (["-m", "agents.evaluate", "--env", "cbf_gym/UnicycleNav-v0", "--policy", "clf", "--episodes", "0"],
         "--episodes"),
        (["-m", "agents.evaluate", "--env", "cbf_gym/UnicycleNav-v0", "--policy", "zero", "--env-kwargs", "level"],
         "key=value"),
        (["-m", "agents.train", "--algo", "ppo", "--env", "cbf_gym/UnicycleNav-v0", "--filter", "off",
          "--timesteps", "10", "--out", "X", "--correction-penalty", "0.1"], "need the filter"),
        (["-m", "agents.train", "--algo", "ppo", "--env", "cbf_gym/UnicycleNav-v0", "--filter", "on",
          "--timesteps", "10", "--out", "X", "--env-kwargs", "level=1", "--level", "2"], "contradicts"),
        (["-m", "agents.experiment", "--algos", "ppo", "--timesteps", "ppo=x"], "--timesteps"),
    ],
)
def test_cli_bad_arguments_fail_clearly(tmp_path, args, message):
    proc = subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert proc.returncode != 0
    assert message in proc.stderr


def test_hyperparameter_overrides():
    hp = load_hyperparameters("ppo", ["learning_rate=1e-4", "n_steps=128"])
    assert hp["learning_rate"] == 1e-4 and hp["n_steps"] == 128
    with pytest.raises(ValueError, match="key=value"):
        load_hyperparameters("ppo", ["oops"])
    with pytest.raises(ValueError, match="--algo"):
        load_hyperparameters("a2c")


@pytest.mark.slow
def test_experiment_runner_end_to_end(tmp_path):
    from agents.experiment import build_trials, run_experiment

    trials, skipped = build_trials(["ppo"], ["off", "one-step"], ["none", "correction+observe"], [0], {"ppo": 256},
                                   env_kwargs={"max_episode_steps": 40}, n_envs=1, baselines=["random"])
    assert [t["name"] for t in trials] == ["ppo_off_none_s0", "ppo_one-step_none_s0",
                                           "ppo_one-step_correction-observe_s0", "baseline_random_one-step"]
    assert skipped == []
    assert trials[2]["train"]["observe_filter"] and trials[2]["train"]["horizon"] == 0.0
    records = run_experiment(trials, tmp_path, eval_episodes=2, eval_levels=(1, 2), runner="serial")
    assert len(records) == 4
    for r in records:
        assert set(r["eval"]) == {"L1/on", "L1/off", "L2/on", "L2/off"}
    text = (tmp_path / "results.md").read_text()
    assert "| PPO | one-step | correction+observe,train_level=1 | 256 | 1 | L2 |" in text and "| random | — |" in text
    assert (tmp_path / "learning_curves.png").stat().st_size > 1000
    assert (tmp_path / "intervention_rate.png").is_file()
    # a rerun keeps finished trials (serial runner): nothing is retrained
    before = (tmp_path / "records" / "ppo_off_none_s0.json").stat().st_mtime_ns
    run_experiment(trials[:1], tmp_path, eval_episodes=2, eval_levels=(1,), runner="serial")
    assert (tmp_path / "records" / "ppo_off_none_s0.json").stat().st_mtime_ns == before


def test_build_trials_skips_what_cannot_run():
    from agents.experiment import build_trials

    trials, skipped = build_trials(["ppo", "sac"], ["off", "one-step"], ["none", "correction+observe+executed"],
                                   [0, 1], {"ppo": 10, "sac": 20}, baselines=[])
    names = [t["name"] for t in trials]
    assert "ppo_one-step_correction-observe-executed_s0" not in names and any("ppo" in s for s in skipped)
    assert "sac_one-step_correction-observe-executed_s1" in names
    assert "sac_off_correction-observe-executed_s0" not in names  # signals need the filter
    with pytest.raises(ValueError, match="unknown filter settings"):
        build_trials(["ppo"], ["two-step"], ["none"], [0], {"ppo": 1})


def test_build_trials_label_the_training_level():
    from agents.experiment import build_trials

    def tags(**kw):
        return [t["tags"] for t in build_trials(["ppo"], ["off", "one-step"], ["none", "correction"], [0],
                                                {"ppo": 10}, baselines=[], **kw)[0]]

    level2 = tags(env_kwargs={"level": 2, "max_episode_steps": 40})
    assert [t["variant"] for t in level2] == ["none,train_level=2", "none,train_level=2",
                                              "correction,train_level=2"]
    assert {t["train_level"] for t in level2} == {2}
    assert {t["variant"].rsplit(",", 1)[1] for t in tags(env_kwargs={})} == {"train_level=1"}  # the env's default
    assert {t["train_level"] for t in tags()} == {1}
    with pytest.raises(ValueError, match=r"--env-kwargs level=N\) must be an integer, got 'two'"):
        tags(env_kwargs={"level": "two"})
    with pytest.raises(ValueError, match="no --timesteps"):
        build_trials(["td3"], ["off"], ["none"], [0], {"ppo": 1})


def test_parse_env_kwargs_yaml_values_and_errors():
    from agents.factory import merge_level, parse_env_kwargs

    kw = parse_env_kwargs(["level=0", "max_speed=0.25", "radius_range=[0.2, 0.4]", "motion=bouncing",
                           "terminate_on_collision=false", "time_penalty=1e-3", "n_obstacles=null"])
    assert kw == {"level": 0, "max_speed": 0.25, "radius_range": [0.2, 0.4], "motion": "bouncing",
                  "terminate_on_collision": False, "time_penalty": 1e-3, "n_obstacles": None}
    assert parse_env_kwargs(None) == {} and parse_env_kwargs(["a=x=y"]) == {"a": "x=y"}
    assert parse_env_kwargs(["level:2", "scene=a:b.yaml"]) == {"level": 2, "scene": "a:b.yaml"}  # RL Zoo's form too
    for bad, msg in ((["level"], "key=value"), (["=3"], "key=value"), (["level=1", "level=2"], "twice"),
                     (["level=[1"], "YAML")):
        with pytest.raises(ValueError, match=msg):
            parse_env_kwargs(bad)
    assert merge_level({"max_speed": 0.1}, 2) == {"max_speed": 0.1, "level": 2}
    assert merge_level({"level": 2}, 2) == {"level": 2}
    with pytest.raises(ValueError, match="contradicts"):
        merge_level({"level": 1}, 2)


def test_env_kwargs_reach_the_env_in_evaluate(tmp_path):
    out = tmp_path / "r.json"
    assert evaluate_main(["--env", "cbf_gym/UnicycleNav-v0", "--policy", "zero", "--episodes", "1", "--env-kwargs",
                          "level=2", "n_obstacles=3", "max_episode_steps=5", "--json", str(out),
                          "--no-progress"]) == 0
    data = json.loads(out.read_text())
    assert data["config"]["env_kwargs"] == {"level": 2, "n_obstacles": 3, "max_episode_steps": 5}
    env = make_env("cbf_gym/UnicycleNav-v0", filtered=False, env_kwargs={"level": 2, "n_obstacles": 3})
    env.reset(seed=0)
    assert env.unwrapped.safety_state().obstacle_positions.shape == (3, 2)


def test_train_options_are_validated_before_anything_is_built():
    from agents.train import check_options

    check_options("sac", True, 10, store_executed=True, observe_filter=True, correction_penalty=0.1, horizon=0.0)
    for kwargs, msg in (({"algo": "ppo", "filtered": False, "timesteps": 10, "correction_penalty": 0.1},
                         "need the filter"),
                        ({"algo": "ppo", "filtered": False, "timesteps": 10, "observe_filter": True},
                         "need the filter"),
                        ({"algo": "ppo", "filtered": True, "timesteps": 10, "store_executed": True}, "off-policy"),
                        ({"algo": "ppo", "filtered": True, "timesteps": 10, "correction_penalty": -1.0},
                         "--correction-penalty"),
                        ({"algo": "ppo", "filtered": True, "timesteps": 10, "horizon": -1.0}, "--horizon"),
                        ({"algo": "a2c", "filtered": True, "timesteps": 10}, "--algo")):
        with pytest.raises(ValueError, match=msg):
            check_options(**kwargs)


def test_executed_action_replay_buffer_stores_the_filters_action():
    from gymnasium import spaces

    from agents.buffers import ExecutedActionReplayBuffer

    obs_space = spaces.Box(-1, 1, (3,), np.float32)
    act_space = spaces.Box(-1, 1, (2,), np.float32)
    buf = ExecutedActionReplayBuffer(10, obs_space, act_space, device="cpu", n_envs=2, u_max=(2.0, 1.5))
    obs = np.zeros((2, 3), np.float32)
    proposal = np.array([[1.0, 1.0], [0.5, -0.5]], np.float32)
    infos = [{"filter_executed": np.array([1.0, -0.75])}, {}]  # env 1 unfiltered: its proposal stays
    buf.add(obs, obs, proposal, np.zeros(2), np.zeros(2), infos)
    np.testing.assert_allclose(buf.actions[0], [[0.5, -0.5], [0.5, -0.5]])
    assert buf.replaced == 1
    with pytest.raises(TypeError, match="u_max"):
        ExecutedActionReplayBuffer(10, obs_space, act_space, device="cpu", u_max=(2.0, -1.0))


@pytest.mark.slow
def test_signals_on_a_short_sac_run(tmp_path):
    out = tmp_path / "sac"
    summary = train("sac", "cbf_gym/UnicycleNav-v0", filtered=True, timesteps=300, seed=0, out=out,
                    overrides=["learning_starts=100", "batch_size=32"], eval_freq=10**9, eval_episodes=1,
                    progress=False, env_kwargs={"max_episode_steps": 50}, correction_penalty=0.2,
                    observe_filter=True, store_executed=True, horizon=0.0)
    assert summary["buffer_actions_replaced"] == 300
    assert summary["config"]["observe_filter"] and summary["config"]["horizon"] == 0.0
    # evaluate recognises a filter-observing model by its observation size, with and without the filter
    for flag in ("on", "off"):
        result = tmp_path / f"{flag}.json"
        assert evaluate_main(["--env", "cbf_gym/UnicycleNav-v0", "--policy", str(out / "model.zip"), "--episodes",
                              "1", "--filter", flag, "--env-kwargs", "max_episode_steps=20", "--json", str(result),
                              "--no-progress"]) == 0
        assert json.loads(result.read_text())["config"]["observe_filter"] is True


@pytest.mark.slow
def test_vectorized_training_matches_the_single_env_path(tmp_path):
    from cbf_gym.viz.plots import read_csv_columns

    cols = {}
    for vectorized in (False, True):
        out = tmp_path / str(vectorized)
        summary = train("ppo", "cbf_gym/UnicycleNav-v0", filtered=True, timesteps=1024, seed=0, out=out, n_envs=4,
                        overrides=["n_steps=128", "batch_size=64"], eval_freq=10**9, eval_episodes=1, progress=False,
                        horizon=0.0, correction_penalty=0.1, observe_filter=True, vectorized=vectorized,
                        env_kwargs={"max_episode_steps": 60})
        assert summary["config"]["vectorized"] is vectorized
        cols[vectorized] = read_csv_columns(out / "episodes.csv")
    # env i of the batched env is the single env seeded seed + i: the same episodes, penalties and interventions
    assert cols[True]["length"].size == cols[False]["length"].size > 0
    for key in ("length", "interventions", "collisions", "success"):
        np.testing.assert_array_equal(cols[True][key], cols[False][key])
    np.testing.assert_allclose(cols[True]["return"], cols[False]["return"], atol=1e-5)


def test_make_env_never_stacks_or_drops_the_filter_of_a_safe_id():
    env = make_env("cbf_gym/SafeUnicycleNav-v0", filtered=True)
    filters = 0
    layer = env
    while isinstance(layer, gym.Wrapper):
        filters += isinstance(layer, SafetyFilter)
        layer = layer.env
    assert filters == 1
    with pytest.raises(ValueError, match="plain id cbf_gym/UnicycleNav-v0"):
        make_env("cbf_gym/SafeUnicycleNav-v0", filtered=False)
    with pytest.raises(ValueError, match="horizon"):
        make_env("cbf_gym/SafeUnicycleNav-v0", filtered=True, filter_kwargs={"horizon": 0})
