"""SafetyFilter's training-signal options equal the composable FilterFeedback wrapper they delegate to."""

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import cbf_gym  # noqa: F401
from cbf_gym import SafetyFilter
from cbf_gym.wrappers.feedback import FEEDBACK_SIZE, FilterFeedback


def _roll(env, steps=60, seed=3):
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    rewards = []
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        out.append(obs)
        rewards.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rewards)


@pytest.mark.parametrize("kwargs", [{"correction_penalty": 0.3}, {"observe_filter": True},
                                    {"correction_penalty": 0.2, "observe_filter": True, "intervention_penalty": 0.1}])
def test_kwargs_equal_the_feedback_wrapper(kwargs):
    filt_kw = {k: v for k, v in kwargs.items() if k == "intervention_penalty"}
    fb_kw = {k: v for k, v in kwargs.items() if k != "intervention_penalty"}
    a = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=2), horizon=0, **kwargs)
    b = FilterFeedback(SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=2), horizon=0, **filt_kw), **fb_kw)
    assert a.observation_space == b.observation_space
    oa, ra = _roll(a)
    ob, rb = _roll(b)
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(ra, rb)
    assert np.any(ra != 0.0)


def test_penalty_is_k_times_the_correction():
    plain = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=1), horizon=0)
    pen = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=1), horizon=0, correction_penalty=0.5)
    for env in (plain, pen):
        env.reset(seed=1)
    a = np.array([1.0, 0.0], dtype=np.float32)
    for _ in range(30):
        _, r0, *_ , info = plain.step(a)
        _, r1, *_ = pen.step(a)
        assert r1 == pytest.approx(r0 - 0.5 * info["filter_correction"], abs=1e-12)


def test_observe_filter_space_checker_and_pickle():
    env = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0"), observe_filter=True)
    base = gym.make("cbf_gym/UnicycleNav-v0").observation_space
    assert env.observation_space.shape == (base.shape[0] + FEEDBACK_SIZE,)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # gymnasium notes that every wrapped env differs from its unwrapped version; nothing else may warn
        warnings.filterwarnings("ignore", message=r".*is different from the unwrapped version")
        check_env(env)
        sb3_check_env(env)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.observe_filter and clone.observation_space == env.observation_space


@pytest.mark.parametrize(("kwargs", "err", "match"), [
    ({"correction_penalty": -1.0}, ValueError, "correction_penalty"),
    ({"correction_penalty": float("nan")}, ValueError, "correction_penalty"),
    ({"correction_penalty": "0.1"}, TypeError, "correction_penalty"),
])
def test_bad_signal_options_are_rejected(kwargs, err, match):
    with pytest.raises(err, match=match):
        SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0"), **kwargs)


@pytest.mark.parametrize("level", [0, 1, 2])
@pytest.mark.parametrize("horizon", [0, 3.0])
def test_compiled_default_path_equals_the_qp_solver_path(level, horizon):
    """The default pure filter (compiled one-world kernel) answers as the daqp QP path does, fallback included."""
    fast = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=level), horizon=horizon)
    ref = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=level), horizon=horizon, backend="daqp")
    assert not fast.qp_path and ref.qp_path
    rng = np.random.default_rng(level)
    infeasible = 0
    for episode in range(4):
        fast.reset(seed=episode)
        ref.reset(seed=episode)
        for _ in range(150):
            # full speed ahead or astern with a random turn: drives into traffic, so QPs turn infeasible
            a = np.array([1.0 if episode % 2 == 0 else -1.0, rng.uniform(-1, 1)], dtype=np.float32)
            *_, term_f, trunc_f, fi = fast.step(a)
            *_, term_r, trunc_r, ri = ref.step(a)
            np.testing.assert_allclose(fi["filter_executed"], ri["filter_executed"], atol=1e-8)
            for key in ("filter_feasible", "filter_fallback", "filter_status", "filter_plan"):
                assert fi[key] == ri[key], key
            assert fi["filter_min_h"] == pytest.approx(ri["filter_min_h"], abs=1e-9)
            infeasible += not fi["filter_feasible"]
            assert (term_f, trunc_f) == (term_r, trunc_r)
            if term_f or trunc_f:
                break
    if level == 2:
        assert infeasible > 0  # the fallback was exercised
