"""The penalty warm-up: ramp_scale, the setters it calls, and PenaltyRampCallback inside agents.train."""

import csv

import gymnasium as gym
import numpy as np
import pytest

import cbf_gym  # noqa: F401
from agents.callbacks import PenaltyRampCallback, check_ramp, ramp_scale
from agents.train import check_options, train
from cbf_gym import SafetyFilter, VectorSafetyFilter
from cbf_gym.wrappers.feedback import FilterFeedback, VectorFilterFeedback


def test_ramp_scale_is_zero_then_linear_then_one():
    assert [ramp_scale(p, 0.2, 0.6) for p in (0.0, 0.1, 0.2, 0.3, 0.6, 0.9)] == pytest.approx(
        [0.0, 0.0, 0.0, 0.25, 1.0, 1.0])
    assert [ramp_scale(p, 0.5, 0.5) for p in (0.49, 0.5, 0.51)] == [0.0, 1.0, 1.0]
    assert ramp_scale(0.0, 0.0, 0.0) == 1.0
    for start, end in ((-0.1, 0.5), (0.6, 0.5), (0.2, 1.5), (float("nan"), 0.5)):
        with pytest.raises(ValueError, match="--penalty-ramp"):
            check_ramp(start, end)


@pytest.mark.parametrize("make, names", [
    (lambda: SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0")), ("correction_penalty", "intervention_penalty")),
    (lambda: FilterFeedback(SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0"))), ("correction_penalty",)),
    (lambda: VectorSafetyFilter(gym.make_vec("cbf_gym/UnicycleNav-v0", 2, vectorization_mode="vector_entry_point")),
     ("intervention_penalty",)),
    (lambda: VectorFilterFeedback(VectorSafetyFilter(
        gym.make_vec("cbf_gym/UnicycleNav-v0", 2, vectorization_mode="vector_entry_point"))), ("correction_penalty",)),
])
def test_setters_validate_and_leave_the_weight_alone_on_bad_input(make, names):
    env = make()
    for name in names:
        setter = getattr(env, f"set_{name}")
        setter(0.25)
        assert getattr(env, name) == 0.25
        for bad, err in ((-1.0, ValueError), (float("inf"), ValueError), ("0.1", TypeError), (True, TypeError)):
            with pytest.raises(err, match=name):
                setter(bad)
            assert getattr(env, name) == 0.25
    env.close()


def test_a_set_penalty_takes_effect_on_the_next_step():
    scene = {"start": (0.0, 0.0, 0.0), "goal": (4.0, 0.0, 0.0), "obstacles": [{"position": (1.2, 0.0), "radius": 0.4}]}
    plain = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", **scene))
    fed = FilterFeedback(SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", **scene)), correction_penalty=0.0)
    plain.reset(seed=0)
    fed.reset(seed=0)
    seen = 0
    for t in range(20):
        fed.get_wrapper_attr("set_correction_penalty")(0.1 * t)  # what env_method reaches through Monitor etc.
        _, r0, *_, info = plain.step(np.array([1.0, 0.0], dtype=np.float32))
        _, r1, *_ = fed.step(np.array([1.0, 0.0], dtype=np.float32))
        assert r1 == pytest.approx(r0 - 0.1 * t * info["filter_correction"], abs=1e-12)
        seen += info["filter_correction"] > 1e-3
    assert seen, "the head-on scene never made the filter correct"


def test_ramp_options_are_checked_before_anything_is_built():
    check_options("ppo", True, 10, correction_penalty=0.1, penalty_ramp=(0.2, 0.5))
    for kwargs, msg in (({"penalty_ramp": (0.2, 0.5)}, "needs a penalty"),
                        ({"correction_penalty": 0.1, "penalty_ramp": (0.5, 0.2)}, "START <= END"),
                        ({"correction_penalty": 0.1, "penalty_ramp": (0.5,)}, "START END")):
        with pytest.raises(ValueError, match=msg):
            check_options("ppo", True, 10, **kwargs)
    with pytest.raises(ValueError, match="correction_penalty"):
        PenaltyRampCallback(correction_penalty=-1.0)


def _train(tmp_path, name, vectorized=False, **kwargs):
    from cbf_gym.viz.plots import read_csv_columns

    out = tmp_path / name
    train("ppo", "cbf_gym/UnicycleNav-v0", filtered=True, timesteps=1024, seed=0, out=out, n_envs=2,
          overrides=["n_steps=128", "batch_size=64"], eval_freq=10**9, eval_episodes=1, progress=False,
          horizon=0.0, env_kwargs={"max_episode_steps": 60}, vectorized=vectorized, **kwargs)
    with (out / "progress.csv").open() as fh:  # SB3's CSV: one row per rollout, blank where a key was not logged
        rows = list(csv.DictReader(fh))
    progress = {key: np.array([float(r[key]) for r in rows if r.get(key)]) for key in rows[0]}
    return read_csv_columns(out / "episodes.csv"), progress


@pytest.mark.slow
@pytest.mark.parametrize("vectorized", [False, True])
def test_ramp_endpoints_equal_no_penalty_and_full_penalty(tmp_path, vectorized):
    penalties = {"correction_penalty": 0.5, "intervention_penalty": 0.2}
    none, _ = _train(tmp_path, "none", vectorized)
    never, _ = _train(tmp_path, "never", vectorized, **penalties, penalty_ramp=(1.0, 1.0))
    full, _ = _train(tmp_path, "full", vectorized, **penalties)
    always, _ = _train(tmp_path, "always", vectorized, **penalties, penalty_ramp=(0.0, 0.0))
    assert none["return"].size > 0 and not np.allclose(none["return"], full["return"])
    np.testing.assert_allclose(never["return"], none["return"], atol=1e-5)  # ramp never reached: no penalty
    np.testing.assert_allclose(always["return"], full["return"], atol=1e-5)  # ramp done at once: full penalty
    _, progress = _train(tmp_path, "ramp", vectorized, **penalties, penalty_ramp=(0.25, 0.75))
    k = progress["train/correction_penalty"]
    assert k[0] == pytest.approx(0.0) and k[-1] == pytest.approx(0.5)
    assert np.all(np.diff(k) >= 0) and np.any((k > 0) & (k < 0.5))
    np.testing.assert_allclose(progress["train/intervention_penalty"], k * 0.4, atol=1e-9)
