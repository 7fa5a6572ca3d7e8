"""cbf_gym.sb3.VecEnvAdapter meets Stable-Baselines3's VecEnv expectations, and PPO / SAC learn through it."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO, SAC
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecMonitor

import cbf_gym
from cbf_gym.sb3 import VecEnvAdapter

N = 3
STEPS = 5  # a short episode limit, so that episodes end inside the tests
EPISODE_KEYS = ("filter_episode_interventions", "filter_episode_intervention_rate", "filter_episode_infeasible",
                "filter_episode_mean_correction", "filter_episode_unverified")


def _native(filtered: bool = True, steps: int = STEPS) -> VecEnvAdapter:
    envs = gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=N, vectorization_mode="vector_entry_point",
                        max_episode_steps=steps)
    return VecEnvAdapter(cbf_gym.VectorSafetyFilter(envs, horizon=0) if filtered else envs)


def _sync(filtered: bool = True) -> VecEnvAdapter:
    envs = gym.vector.SyncVectorEnv([lambda: Monitor(gym.make("cbf_gym/UnicycleNav-v0", max_episode_steps=STEPS))
                                     for _ in range(N)])
    return VecEnvAdapter(cbf_gym.VectorSafetyFilter(envs, horizon=0) if filtered else envs)


def test_import_cbf_gym_does_not_import_sb3() -> None:
    code = "import sys, cbf_gym; assert 'stable_baselines3' not in sys.modules and 'cbf_gym.sb3' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("make", [_native, _sync])
def test_shapes_dtypes_and_terminal_observation(make) -> None:
    venv = make()
    assert venv.num_envs == N
    obs = venv.reset()
    assert obs.shape == (N, *venv.observation_space.shape) and obs.dtype == np.float32
    assert len(venv.reset_infos) == N
    rng = np.random.default_rng(0)
    ended = 0
    for t in range(2 * STEPS + 1):
        obs, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (N, 2)).astype(np.float32))
        assert obs.shape == (N, *venv.observation_space.shape) and obs.dtype == np.float32
        assert rewards.shape == (N,) and rewards.dtype == np.float32
        assert dones.shape == (N,) and dones.dtype == np.bool_
        assert isinstance(infos, list) and len(infos) == N
        for i in range(N):
            assert infos[i]["filter_executed"].shape == (2,)  # the filter acted in every world, every step
            if dones[i]:
                ended += 1
                term = infos[i]["terminal_observation"]
                assert term.shape == obs[i].shape and not np.array_equal(term, obs[i])
                assert infos[i]["TimeLimit.truncated"] == (t % STEPS == STEPS - 1)
                assert all(k in infos[i] for k in EPISODE_KEYS)
            else:
                assert "terminal_observation" not in infos[i]
                assert not any(k in infos[i] for k in EPISODE_KEYS)
    assert ended >= N  # every world ended at least once (the 5-step limit) and was reset by the adapter


def test_same_step_autoreset_env() -> None:
    """A same-step-autoreset SyncVectorEnv: terminal observations and totals come from final_obs / final_info."""
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("cbf_gym/UnicycleNav-v0", max_episode_steps=STEPS)] * N,
                                    autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    venv = VecEnvAdapter(cbf_gym.VectorSafetyFilter(envs, horizon=0))
    venv.seed(0)
    first = venv.reset()
    for t in range(STEPS):
        obs, _, dones, infos = venv.step(np.zeros((N, 2), dtype=np.float32))
        assert dones.all() == (t == STEPS - 1)
    for i in range(N):
        assert infos[i]["TimeLimit.truncated"] and infos[i]["terminal_observation"].shape == obs[i].shape
        assert infos[i]["filter_episode_interventions"] >= 0.0
    np.testing.assert_array_equal(obs.shape, first.shape)
    assert not np.array_equal(obs, infos[0]["terminal_observation"][None].repeat(N, 0))


def test_vecmonitor_episode_stats_and_filter_totals() -> None:
    venv = VecMonitor(_native(), info_keywords=EPISODE_KEYS)
    venv.reset()
    episodes = []
    for _ in range(2 * STEPS):
        _, _, dones, infos = venv.step(np.ones((N, 2), dtype=np.float32))
        episodes += [infos[i]["episode"] for i in np.flatnonzero(dones)]
    assert len(episodes) >= N
    for ep in episodes:
        assert ep["l"] <= STEPS and np.isfinite(ep["r"])
        assert 0.0 <= ep["filter_episode_intervention_rate"] <= 1.0
    assert any(ep["l"] == STEPS for ep in episodes)


@pytest.mark.parametrize("make", [_native, _sync])
def test_seed_reproduces_resets(make) -> None:
    venv = make()
    assert venv.seed(3) == [3, 4, 5]
    first = venv.reset()
    venv.seed(3)
    np.testing.assert_array_equal(venv.reset(), first)
    venv.seed(4)
    assert not np.array_equal(venv.reset(), first)
    single = gym.make("cbf_gym/UnicycleNav-v0")
    np.testing.assert_array_equal(first[1], single.reset(seed=4)[0])  # world i is the single env seeded s + i


def test_attributes_methods_and_wrappers() -> None:
    sync = _sync()
    sync.reset()
    assert sync.get_attr("goal_tolerance") == [gym.make("cbf_gym/UnicycleNav-v0").unwrapped.goal_tolerance] * N
    states = sync.env_method("safety_state", indices=[0, 2])
    assert len(states) == 2 and all(isinstance(s, cbf_gym.SafetyState) for s in states)
    sync.set_attr("progress_weight", 2.0, indices=1)
    weights = sync.get_attr("progress_weight")
    assert weights[1] == 2.0 and weights[0] == weights[2] != 2.0
    assert sync.env_is_wrapped(Monitor) == [True] * N
    native = _native()
    native.reset()
    assert native.get_attr("num_envs") == [N] * N
    batch = native.env_method("safety_batch", indices=0)[0]
    assert isinstance(batch, cbf_gym.SafetyBatch) and batch.n_envs == N
    assert native.env_is_wrapped(Monitor) == [False] * N


@pytest.mark.slow
def test_learning_through_the_adapter_ppo() -> None:
    venv = VecMonitor(_native(steps=100), info_keywords=EPISODE_KEYS)
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=64, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=6 * N * 128)  # 2,304 steps: six rollouts, six updates
    assert model.num_timesteps >= 6 * N * 128
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (N, 2)


@pytest.mark.slow
def test_learning_through_the_adapter_sac() -> None:
    venv = VecMonitor(_native(), info_keywords=EPISODE_KEYS)
    model = SAC("MlpPolicy", venv, learning_starts=60, batch_size=32, train_freq=1, gradient_steps=1, seed=0,
                device="cpu", policy_kwargs={"net_arch": [32, 32]})
    model.learn(total_timesteps=1200)
    assert model.num_timesteps >= 1200 and model.replay_buffer.size() > 0
    # SB3's replay buffer kept the terminal observations the adapter handed it (5-step episodes)
    assert model.replay_buffer.dones[: model.replay_buffer.size()].any()


def test_split_infos_hold_python_scalars_masked_keys_and_reject_a_short_column() -> None:
    """Per-world infos: Python scalars (as a single env's), rows as arrays, masked keys only where set."""
    venv = _native()
    venv.reset()
    _, _, _, infos = venv.step(np.ones((N, 2), dtype=np.float32))
    assert type(infos[0]["filter_intervened"]) is bool and type(infos[0]["filter_correction"]) is float
    assert type(infos[0]["filter_plan"]) is str and infos[0]["filter_executed"].shape == (2,)
    mask = np.array([True, False, True])
    split = venv._split({"a": np.arange(3.0), "b": np.array([1, 2, 3]), "_b": mask})
    assert [d.get("b") for d in split] == [1, None, 3] and [d["a"] for d in split] == [0.0, 1.0, 2.0]
    with pytest.raises(ValueError, match="'a'"):
        venv._split({"a": np.arange(2.0)})
