"""The horizon layer's guarantee: with predictable obstacles, no collision within T of a verified plan.

A plan verified at step t ("qp" or "searched") covers steps t … t + S − 1 (S = T/dt); a "backup" step executes
the rest of such a plan. So every collision must happen after the coverage of the last verified plan has
run out, and an episode verified on every step never collides.
"""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cbf_gym
from agents.adversarial import POLICIES, make_policy
from cbf_gym import SafetyFilter
from cbf_gym.control.horizon_layer import PLAN_KINDS

PREDICTABLE = {"0": {"level": 0}, "1": {"level": 1}, "2": {"level": 2}, "2-slow": {"level": 2, "max_speed": 0.25}}


def _episode(setting: dict, policy: str, seed: int, steps: int, horizon: float = 3.0):
    env = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", **setting), horizon=horizon)
    pi = make_policy(policy, env, seed)
    obs, _ = env.reset(seed=seed)
    kinds, collided, info = [], [], {}
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(pi.predict(obs)[0])
        kinds.append(info["filter_plan"])
        collided.append(info["collision"])
        assert info["filter_plan"] in PLAN_KINDS
        if term or trunc:
            break
    return env, kinds, collided, info


def _assert_guarantee(kinds, collided, s):
    end = -1  # last step covered by a verified plan
    for t, (kind, hit) in enumerate(zip(kinds, collided, strict=True)):
        if kind in ("qp", "searched"):
            end = t + s - 1
        elif kind == "backup":
            assert t <= end, "a backup step outside the coverage of the plan it continues"
        if hit:
            assert t > end, f"collision at step {t} inside the coverage of a verified plan (up to {end})"


@settings(max_examples=12, deadline=None)
@given(setting=st.sampled_from(sorted(PREDICTABLE)), policy=st.sampled_from(sorted(POLICIES)),
       seed=st.integers(0, 100_000))
def test_no_collision_within_the_horizon_of_a_verified_plan(setting, policy, seed):
    env, kinds, collided, _info = _episode(PREDICTABLE[setting], policy, seed, steps=120)
    _assert_guarantee(kinds, collided, env.layer.steps)
    if all(k != "none" for k in kinds):
        assert not any(collided)


def test_regression_plan_runs_out_pinned_at_a_wall():
    """Found by the stress benchmark (level 2, reverse-turn, seed 2): the policy pins the robot at a wall,
    no new plan verifies, the last one (brake) is executed to its end and the collision comes one step
    after its coverage: the guarantee's boundary, not a violation (the oracle finds no escape 1 s before)."""
    env, kinds, collided, _info = _episode(PREDICTABLE["2"], "reverse-turn", 2, steps=300)
    _assert_guarantee(kinds, collided, env.layer.steps)
    if any(collided):
        t = collided.index(True)
        assert kinds[t] == "none"
        last = max(i for i, k in enumerate(kinds[:t]) if k in ("qp", "searched"))
        assert t - last >= env.layer.steps


@pytest.mark.parametrize(("setting", "policy", "seed"), [("2-slow", "random", 180075),
                                                         ("2-slow", "reverse-ram", 180021),
                                                         ("2", "reverse-turn", 180017)])
def test_regression_a_plan_that_ends_stopped_where_staying_would_be_hit_starts_the_held_search(setting, policy,
                                                                                               seed):
    """Found by the stress benchmark on fresh seeds 180000: the robot braked next to a wall with an obstacle
    closing, and rode that brake to its plan's end (29 steps of a plan that verified only over what was left of it);
    then nothing could leave. The held search now also runs when staying where the plan ends would not stay clear
    to the horizon's end, and finds the escape while there is one."""
    env, kinds, collided, _info = _episode(PREDICTABLE[setting], policy, seed, steps=300)
    _assert_guarantee(kinds, collided, env.layer.steps)
    assert not any(collided)


@pytest.mark.slow
@pytest.mark.parametrize("policy", sorted(POLICIES))
def test_verified_episodes_never_collide_level_2(policy):
    for seed in range(3):
        env, kinds, collided, info = _episode(PREDICTABLE["2"], policy, 1000 + seed, steps=300)
        _assert_guarantee(kinds, collided, env.layer.steps)
        assert info["filter_episode_unverified"] == sum(k == "none" for k in kinds)  # 300 steps: truncated
        if info["filter_episode_unverified"] == 0:
            assert not any(collided)


def test_episode_statistics_report_unverified_steps():
    _env, kinds, _collided, info = _episode(PREDICTABLE["1"], "ram", 5, steps=1000)
    assert "filter_episode_unverified" in info
    assert info["filter_episode_unverified"] == sum(k == "none" for k in kinds)
    assert np.isfinite(info["filter_plan_clearance"])


@pytest.mark.parametrize("scene", ["cbf_gym/PaperStatic-v0", "cbf_gym/PaperDynamic-v0"])
def test_paper_scenes_reach_the_goal_through_the_layer(scene):
    """The paper's controller (clf=True, previous control as the proposal) with the layer on: the goal, and
    the layer never overrides the QP (every step "qp")."""
    env = SafetyFilter(gym.make(scene), clf=True, sampled_data=False)
    assert env.layer is not None
    env.reset(seed=0)
    prev = np.zeros(2)
    kinds = []
    for _ in range(400):
        _, _, term, trunc, info = env.step(prev)
        prev = info["filter_executed"] / env.params.robot.u_max
        kinds.append(info["filter_plan"])
        assert not info["collision"]
        if term or trunc:
            break
    assert info["is_success"]
    assert set(kinds) == {"qp"}


def test_horizon_argument_validation():
    base = gym.make("cbf_gym/PaperStatic-v0")
    with pytest.raises(ValueError, match="horizon"):
        SafetyFilter(base, horizon=-1.0)
    with pytest.raises(TypeError, match="horizon"):
        SafetyFilter(base, horizon="3 s")
    with pytest.raises(ValueError, match="two steps"):
        SafetyFilter(base, horizon=0.1)
    assert SafetyFilter(base, horizon=0).layer is None
    assert cbf_gym.SafetyFilter(base).horizon == cbf_gym.Params().horizon.horizon


def test_regression_without_a_verified_plan_the_layer_executes_the_qp_answer():
    """Found by the nominal-controller benchmark (CLFPolicy, level 2, seed 10,032): no plan verifies at the start;
    the layer used to execute the proposal (full reverse) and was hit at 0.5 s with every QP feasible. Without a
    verified plan it now executes the solved QP's answer, exactly as the one-step filter does. (The held search
    finds a plan here from the first step, so it is switched off to keep the plan-less start; with it on, the
    episode starts verified and stays collision-free too.)"""
    from agents.policies import CLFPolicy
    from cbf_gym.params import HorizonParams, Params

    no_hold = Params(horizon=HorizonParams(hold_times=()))
    runs = {}
    for hz, params in ((0.0, None), (3.0, no_hold), ("held", None)):
        env = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=2), horizon=3.0 if hz == "held" else hz,
                           params=params)
        pi = CLFPolicy(env)
        obs, _ = env.reset(seed=10_032)
        infos = []
        for _ in range(60):
            obs, _, term, trunc, info = env.step(pi.predict(obs)[0])
            infos.append(info)
            if term or trunc:
                break
        runs[hz] = infos
    one, layer, held = runs[0.0], runs[3.0], runs["held"]
    assert held[0]["filter_plan"] == "searched" and not any(i["collision"] for i in held)
    first = next(i for i, info in enumerate(layer) if info["filter_plan"] != "none")
    assert first > 0
    for a, b in zip(one[:first], layer[:first], strict=True):
        np.testing.assert_array_equal(a["filter_executed"], b["filter_executed"])
    assert not any(i["collision"] for i in layer)
    for info in layer:
        if info["filter_plan"] == "none" and info["filter_feasible"]:
            assert info["filter_fallback"] == ""
