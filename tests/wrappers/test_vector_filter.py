"""VectorSafetyFilter gives each world what SafetyFilter gives it (1e-9), fallback and episode totals included."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import cbf_gym
from cbf_gym import SafetyFilter, VectorSafetyFilter
from cbf_gym.wrappers.vector_filter import STEP_KEYS

N = 6
TOL = 1e-9
# The single filter's maximin fallback calls daqp at its default tolerances (primal 1e-6), and its answers sit
# ~1e-9 from the exact optimum the batched solver returns (measured: 1.02e-9 at most in these runs).
FALLBACK_TOL = 1e-8


Spec = dict[str, Any]


def _specs(level: int | list[Spec]) -> list[Spec]:
    if isinstance(level, list):
        return level
    return [{"id": "cbf_gym/UnicycleNav-v0", "level": level}] * N


def _make(spec: Spec) -> gym.Env[Any, Any]:
    return gym.make(**spec, max_episode_steps=60)


def _single_envs(level: int | list[Spec], **filter_kwargs: Any) -> gym.vector.SyncVectorEnv:
    return gym.vector.SyncVectorEnv([(lambda spec=spec: SafetyFilter(_make(spec), **filter_kwargs))
                                     for spec in _specs(level)], observation_mode="different")


def _bare_envs(level: int | list[Spec]) -> gym.vector.SyncVectorEnv:
    # "different": the scenes' observation bounds differ (arena sizes); shapes agree
    return gym.vector.SyncVectorEnv([(lambda spec=spec: _make(spec)) for spec in _specs(level)],
                                    observation_mode="different")


def _actions(rng: np.random.Generator, t: int, obs: np.ndarray) -> np.ndarray:
    """Random proposals, some beyond the box, and adversarial ones: full speed at the nearest obstacle."""
    a = rng.uniform(-1.3, 1.3, (N, 2))
    if t % 3 == 0:
        a[:, 0] = 1.0  # straight ahead at full speed
        a[:, 1] = np.sign(rng.normal(size=N)) * rng.choice([0.0, 1.0], N)
    return a


def _active_mask(indices: tuple[int, ...], n_obs: int, m: int, width: int) -> np.ndarray:
    mask = np.zeros(width, dtype=bool)
    for j in indices:
        mask[j if j < n_obs else m + (j - n_obs)] = True
    return mask


def _compare(level: int | list[Spec], steps: int, seed: int, **kwargs: Any) -> dict[str, int]:
    ref = _single_envs(level, **kwargs)
    bare = _bare_envs(level)
    vec = VectorSafetyFilter(bare, **kwargs)
    o_ref, _ = ref.reset(seed=seed)
    o_vec, _ = vec.reset(seed=seed)
    np.testing.assert_array_equal(o_ref, o_vec)
    rng = np.random.default_rng(seed)
    seen = {"fallback": 0, "final": 0, "solved": 0, "autoreset": 0}
    for t in range(steps):
        a = _actions(rng, t, o_ref)
        counts = [e.unwrapped.safety_state().n_obstacles for e in bare.envs]
        m = max(counts)
        o_ref, r_ref, te_ref, tr_ref, i_ref = ref.step(a)
        o_vec, r_vec, te_vec, tr_vec, i_vec = vec.step(a)
        np.testing.assert_allclose(o_vec, o_ref, atol=1e-5)  # float32 observations of states equal to 1e-9
        np.testing.assert_allclose(r_vec, r_ref, atol=TOL)
        np.testing.assert_array_equal(te_vec, te_ref)
        np.testing.assert_array_equal(tr_vec, tr_ref)
        live = i_ref.get("_filter_executed", np.zeros(N, dtype=bool))  # absent: every world is auto-reset
        for key in STEP_KEYS:
            np.testing.assert_array_equal(i_vec["_" + key], live, err_msg=key)
        seen["autoreset"] += int((~live).sum())
        for i in np.flatnonzero(live):
            tol = FALLBACK_TOL if i_ref["filter_fallback"][i] == "maximin" else TOL
            for key in ("filter_proposed", "filter_executed"):
                np.testing.assert_allclose(i_vec[key][i], i_ref[key][i], atol=tol, rtol=0, err_msg=key)
            for key in ("filter_correction", "filter_slack", "filter_min_h", "filter_plan_clearance"):
                np.testing.assert_allclose(i_vec[key][i], i_ref[key][i], atol=tol, rtol=0, err_msg=key)
            for key in ("filter_intervened", "filter_status", "filter_feasible", "filter_fallback", "filter_plan"):
                assert i_vec[key][i] == i_ref[key][i], (key, t, i)
            width = i_vec["filter_active"].shape[1]
            expected = _active_mask(i_ref["filter_active"][i], counts[i], m, width)
            np.testing.assert_array_equal(i_vec["filter_active"][i], expected)
            seen["fallback"] += i_ref["filter_fallback"][i] != ""
            seen["solved"] += i_ref["filter_status"][i] == "solved"
        for key in ("filter_episode_interventions", "filter_episode_intervention_rate", "filter_episode_infeasible",
                    "filter_episode_mean_correction", "filter_episode_unverified"):
            if "_" + key in i_ref:
                np.testing.assert_array_equal(i_vec["_" + key], i_ref["_" + key])
                for i in np.flatnonzero(i_ref["_" + key]):
                    assert i_vec[key][i] == pytest.approx(i_ref[key][i], abs=TOL)
                    seen["final"] += 1
            else:
                assert "_" + key not in i_vec or not i_vec["_" + key].any()
    return seen


MIXED = [{"id": "cbf_gym/UnicycleNav-v0", "level": 0}, {"id": "cbf_gym/PaperStatic-v0"},
         {"id": "cbf_gym/UnicycleNav-v0", "level": 2}, {"id": "cbf_gym/PaperDynamic-v0"},
         {"id": "cbf_gym/UnicycleNav-v0", "level": 1}, {"id": "cbf_gym/UnicycleNav-v0", "level": 2}]


def test_mixed_scene_sizes_padding_matches_safety_filter() -> None:
    """4, 2, 8, 2, 6 and 8 obstacles, walls or none: obstacle and wall rows padded in one batch."""
    _compare(MIXED, 100, seed=11, horizon=0)
    assert _compare_same_states(MIXED, 60, seed=12, horizon=0, clf=True) > 300


@pytest.mark.parametrize("level", [0, 1, 2])
def test_one_step_filter_matches_safety_filter(level: int) -> None:
    seen = _compare(level, 130, seed=10 * level, horizon=0)
    assert seen["final"] > 0 and seen["autoreset"] > 0  # episodes ended (60-step limit) and were auto-reset
    assert seen["solved"] > 0
    if level == 2:
        assert seen["fallback"] > 0  # the maximin fallback was compared too


def _compare_same_states(level: int | list[Spec], steps: int, seed: int, **kwargs: Any) -> int:
    """Each step, SafetyFilter.filter on the very envs the vector filter steps: identical states every step."""
    bare = _bare_envs(level)
    vec = VectorSafetyFilter(bare, **kwargs)
    singles = [SafetyFilter(e, **kwargs) for e in bare.envs]
    vec.reset(seed=seed)
    rng = np.random.default_rng(seed)
    compared = 0
    for t in range(steps):
        a = _actions(rng, t, None)
        live = ~vec._autoreset
        refs = [s.filter(a[i]) if live[i] else None for i, s in enumerate(singles)]
        _, _, _, _, info = vec.step(a)
        for i in np.flatnonzero(live):
            _safe, ref = refs[i]
            tol = FALLBACK_TOL if ref["filter_fallback"] == "maximin" else TOL
            np.testing.assert_allclose(info["filter_executed"][i], ref["filter_executed"], atol=tol, rtol=0)
            if ref["filter_feasible"]:
                assert info["filter_slack"][i] == pytest.approx(ref["filter_slack"], abs=tol)
            for key in ("filter_feasible", "filter_fallback", "filter_status", "filter_intervened"):
                assert info[key][i] == ref[key], (key, t, i)
            compared += 1
    return compared


def test_clf_and_options_match_safety_filter() -> None:
    assert _compare_same_states(2, 80, seed=3, horizon=0, clf=True, intervention_penalty=0.5, margin=0.05) > 300
    assert _compare_same_states(1, 40, seed=4, horizon=0, barrier="traditional", sampled_data=False,
                                on_infeasible="brake", alpha=3.0, intervention_threshold=0.05) > 200
    _compare(1, 40, seed=4, horizon=0, intervention_penalty=0.5, margin=0.05, intervention_threshold=0.05)


def test_horizon_layer_matches_safety_filter() -> None:
    _compare(2, 40, seed=5, horizon=3.0)


@pytest.mark.parametrize(("horizon", "steps"), [(0.0, 90), (3.0, 40)])
def test_native_vector_env_matches_sync_of_single_envs(horizon: float, steps: int) -> None:
    """The native env's batch (motion hints included, for the horizon layer's predictor) = the single envs'."""
    native = VectorSafetyFilter(gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=N, level=2, max_episode_steps=60,
                                             vectorization_mode="vector_entry_point"), horizon=horizon)
    sync = VectorSafetyFilter(_bare_envs(2), horizon=horizon)
    o1, _ = native.reset(seed=7)
    sync.reset(seed=7)
    rng = np.random.default_rng(7)
    for t in range(steps):
        a = _actions(rng, t, o1)
        o1, r1, te1, tr1, i1 = native.step(a)
        _o2, r2, te2, tr2, i2 = sync.step(a)
        np.testing.assert_allclose(i1["filter_executed"], i2["filter_executed"], atol=TOL)
        np.testing.assert_array_equal(i1["filter_fallback"], i2["filter_fallback"])
        np.testing.assert_array_equal(i1["filter_plan"], i2["filter_plan"])
        np.testing.assert_allclose(r1, r2, atol=TOL)
        np.testing.assert_array_equal(te1 | tr1, te2 | tr2)


class _NoSafetyState(gym.Env[np.ndarray, np.ndarray]):
    observation_space = gym.spaces.Box(-1.0, 1.0, (2,))
    action_space = gym.spaces.Box(-1.0, 1.0, (2,))


def test_rejects_bad_input() -> None:
    envs = VectorSafetyFilter(_bare_envs(1), horizon=0)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        envs.step(np.zeros((N + 1, 2)))
    bad = np.zeros((N, 2))
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="finite"):
        envs.step(bad)
    with pytest.raises(ValueError, match="on_infeasible"):
        VectorSafetyFilter(_bare_envs(1), on_infeasible="ignore")
    with pytest.raises(TypeError, match="Box single action space"):
        VectorSafetyFilter(gym.vector.SyncVectorEnv([lambda: gym.make("Pendulum-v1")] * 2))
    with pytest.raises(TypeError, match="safety_batch"):
        VectorSafetyFilter(gym.vector.SyncVectorEnv([_NoSafetyState] * 2))
    with pytest.raises(TypeError, match="horizon"):
        VectorSafetyFilter(_bare_envs(1), horizon=True)


def test_raise_mode_raises_on_an_infeasible_world() -> None:
    envs = VectorSafetyFilter(_bare_envs(2), horizon=0, on_infeasible="raise")
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    with pytest.raises(cbf_gym.InfeasibleQPError):
        for t in range(300):
            envs.step(_actions(rng, t, None))


def test_partial_reset_resets_only_those_worlds_counters() -> None:
    envs = VectorSafetyFilter(gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=N, level=2,
                                           vectorization_mode="vector_entry_point"), horizon=0)
    envs.reset(seed=0)
    for _ in range(5):
        envs.step(np.ones((N, 2)))
    before = envs.episode_statistics()["filter_episode_interventions"].copy()
    assert before.max() > 0
    mask = np.zeros(N, dtype=bool)
    mask[1] = True
    envs.reset(options={"reset_mask": mask})
    after = envs.episode_statistics()["filter_episode_interventions"]
    assert after[1] == 0.0
    np.testing.assert_array_equal(after[~mask], before[~mask])


def test_filter_and_rejected_steps_leave_the_episode_counters_alone() -> None:
    envs = VectorSafetyFilter(gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=N, level=2,
                                           vectorization_mode="vector_entry_point"))
    envs.reset(seed=0)
    for _ in range(5):
        envs.step(np.ones((N, 2)))
    before = envs.episode_statistics()
    assert before["filter_episode_interventions"].max() > 0
    safe, info = envs.filter(np.ones((N, 2)))
    assert info["filter_intervened"].any() and safe.shape == (N, 2)
    bad = np.ones((N, 2))
    bad[1, 0] = np.inf
    with pytest.raises(ValueError, match="finite; rows \\[1\\]"):
        envs.step(bad)
    after = envs.episode_statistics()
    for key, value in before.items():
        np.testing.assert_array_equal(after[key], value, err_msg=key)
    _, _, _, _, info = envs.step(np.ones((N, 2)))
    steps = envs.episode_statistics()["filter_episode_interventions"] - before["filter_episode_interventions"]
    np.testing.assert_array_equal(steps, info["filter_intervened"].astype(float))
