"""SafetyFilter: projection, reporting, fallbacks, validation, determinism, pickling, vector envs."""

import pickle

import gymnasium as gym
import numpy as np
import pytest
from oracles.fallback import worst_condition

import cbf_gym
from agents.policies import CLFPolicy
from cbf_gym import CLFCBFQP, SafetyFilter
from cbf_gym.envs.simulation import simulate
from cbf_gym.params import Params
from cbf_gym.wrappers.safety_filter import EPISODE_KEYS, InfeasibleQPError, sampled_data_drift

STEP_KEYS = {
    "filter_proposed", "filter_executed", "filter_correction", "filter_intervened", "filter_slack",
    "filter_min_h", "filter_active", "filter_status", "filter_feasible", "filter_fallback",
    "filter_plan", "filter_plan_clearance",
}

# An obstacle charging at the robot faster than it can back away: the QP turns infeasible.
CHARGING = {"start": (0.0, 0.0, 0.0), "goal": (4.0, 0.0, 0.0),
            "obstacles": [{"position": (1.3, 0.0), "radius": 0.3, "velocity": (-3.0, 0.0)}]}


def _rollout(env, policy_fn, seed=0, steps=400):
    obs, _ = env.reset(seed=seed)
    infos = []
    for _ in range(steps):
        obs, _, term, trunc, info = env.step(policy_fn(obs))
        infos.append(info)
        if term or trunc:
            break
    return infos


def test_rejects_incompatible_envs_and_bad_arguments():
    with pytest.raises(TypeError, match="Box action space"):
        SafetyFilter(gym.make("CartPole-v1"))
    with pytest.raises(TypeError, match="Box action space"):
        SafetyFilter(gym.make("Pendulum-v1"))
    base = gym.make("cbf_gym/PaperStatic-v0")
    with pytest.raises(ValueError, match="on_infeasible"):
        SafetyFilter(base, on_infeasible="pray")
    with pytest.raises(ValueError, match="barrier"):
        SafetyFilter(base, barrier="hocbf")
    with pytest.raises(ValueError, match="intervention_penalty"):
        SafetyFilter(base, intervention_penalty=-1.0)
    with pytest.raises(ValueError, match="margin"):
        SafetyFilter(base, margin=-0.01)
    with pytest.raises(ValueError, match="alpha"):
        SafetyFilter(base, alpha=0.0)
    with pytest.raises(ValueError, match="backend"):
        SafetyFilter(base, backend="ipopt")


@pytest.mark.parametrize("bad", [np.array([np.nan, 0.0]), np.array([np.inf, 0.0]), np.zeros(3), "fast"])
def test_bad_proposal_raises_and_leaves_state_untouched(bad):
    env = SafetyFilter(gym.make("cbf_gym/PaperDynamic-v0"))
    env.reset(seed=0)
    env.step(np.array([0.5, 0.1], dtype=np.float32))
    before = env.unwrapped.safety_state()
    with pytest.raises(ValueError, match="action"):
        env.step(bad)
    after = env.unwrapped.safety_state()
    np.testing.assert_array_equal(before.robot, after.robot)
    np.testing.assert_array_equal(before.obstacle_positions, after.obstacle_positions)
    assert before.time == after.time


def test_step_info_keys_and_episode_totals_on_final_step_only():
    env = SafetyFilter(gym.make("cbf_gym/PaperStatic-v0", max_episode_steps=30))
    infos = _rollout(env, lambda o: np.array([1.0, 0.0], dtype=np.float32))
    for info in infos:
        assert STEP_KEYS <= set(info)
        assert info["filter_executed"].shape == (2,) and np.all(np.isfinite(info["filter_executed"]))
    assert all(k not in infos[0] for k in EPISODE_KEYS)
    last = infos[-1]
    assert all(k in last for k in EPISODE_KEYS)
    assert last["filter_episode_interventions"] == sum(i["filter_intervened"] for i in infos)
    assert last["filter_episode_intervention_rate"] == pytest.approx(last["filter_episode_interventions"] / len(infos))
    assert last["filter_episode_mean_correction"] == pytest.approx(np.mean([i["filter_correction"] for i in infos]))
    assert env.solve_stats.count == len(infos) and env.solve_stats.median_us > 0


def test_safe_proposals_pass_unchanged_and_unsafe_ones_are_corrected():
    env = SafetyFilter(gym.make("cbf_gym/PaperStatic-v0"))
    env.reset(seed=0)
    # Standing still is safe: no intervention, executed == proposed.
    _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert not info["filter_intervened"] and info["filter_correction"] < 1e-9
    # Full speed straight at the first obstacle (it lies ~1.9 m along θ = 0.67 rad): turn towards it.
    infos = []
    for _ in range(60):
        s = env.unwrapped.safety_state()
        heading = np.arctan2(*(s.obstacle_positions[0] - s.robot[:2])[::-1])
        w = np.clip((heading - s.robot[2]) / 1.5, -1, 1)
        _, _, term, trunc, info = env.step(np.array([1.0, w], dtype=np.float32))
        infos.append(info)
        assert info["min_clearance"] >= 0.0
        if term or trunc:
            break
    assert any(i["filter_intervened"] for i in infos)
    assert all(i["filter_feasible"] for i in infos)
    assert any(i["filter_active"] for i in infos)
    assert not any(i["collision"] for i in infos)


@pytest.mark.parametrize("env_id", ["cbf_gym/PaperStatic-v0", "cbf_gym/PaperDynamic-v0"])
@pytest.mark.parametrize("sampled_data", [False, True])
def test_clf_baseline_through_filter_reproduces_the_paper(env_id, sampled_data):
    """Split form: CLF proposes, the CBF filter projects; same outcome as the single-QP controller.

    With the plain continuous-time CBF (the paper's) both scenes reach the goal. With the default
    sampled-data tightening the static scene's detour ends in the CLF's stall set 0.15 m short of the
    goal (a known weakness of the quadratic V, not a safety event): asserted as such.
    """
    env = SafetyFilter(gym.make(env_id), sampled_data=sampled_data)
    policy = CLFPolicy(env)
    infos = _rollout(env, lambda o: policy.predict(o)[0])
    assert not any(i["collision"] for i in infos)
    assert min(i["min_clearance"] for i in infos) >= 0.0
    assert all(i["filter_feasible"] for i in infos)
    paper = simulate(cbf_gym.paper_static() if "Static" in env_id else cbf_gym.paper_dynamic())
    assert paper.outcome == "goal"
    if sampled_data and "Static" in env_id:
        assert not infos[-1]["is_success"] and infos[-1]["distance_to_goal"] < 0.2
    else:
        assert infos[-1]["is_success"] and len(infos) * 0.1 <= 30.0


def test_clf_filter_with_previous_control_is_the_papers_controller():
    """clf=True, no tightening, proposal = previous executed control: exactly the paper's QP each step."""
    env = SafetyFilter(gym.make("cbf_gym/PaperStatic-v0"), clf=True, sampled_data=False)
    env.reset(seed=0)
    executed = []
    for _ in range(300):
        prev = env.unwrapped.safety_state().previous_action / np.array([2.0, 1.5])
        _, _, term, trunc, info = env.step(prev.astype(np.float64))
        executed.append(info["filter_executed"])
        if term or trunc:
            break
    paper = simulate(cbf_gym.paper_static())
    n = min(len(executed), len(paper.u))
    np.testing.assert_allclose(np.array(executed)[:n], paper.u[:n], atol=1e-6)
    assert info["is_success"]


def test_infeasible_modes():
    """The one-step filter's fallbacks (horizon=0: the layer would dodge the charging obstacle)."""
    make = lambda **kw: SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", **CHARGING), horizon=0, **kw)  # noqa: E731
    for mode in ("fallback", "brake"):
        env = make(on_infeasible=mode)
        infos = _rollout(env, lambda o: np.array([0.0, 0.0], dtype=np.float32), steps=30)
        bad = [i for i in infos if not i["filter_feasible"]]
        assert bad, "the charging obstacle must make some QP infeasible"
        for i in bad:
            assert i["filter_status"] != "solved" and np.all(np.isfinite(i["filter_executed"]))
            assert i["filter_fallback"] in ("maximin", "brake")
            if mode == "brake":
                np.testing.assert_array_equal(i["filter_executed"], [0.0, 0.0])
        assert infos[-1]["filter_episode_infeasible"] == len(bad)
    env = make(on_infeasible="raise")
    env.reset(seed=0)
    with pytest.raises(InfeasibleQPError, match="infeasible"):
        for _ in range(30):
            env.step(np.zeros(2, dtype=np.float32))


def test_maximin_fallback_is_never_worse_than_braking():
    env = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", **CHARGING), on_infeasible="fallback")
    env.reset(seed=0)
    checked = 0
    for _ in range(30):
        s = env.unwrapped.safety_state()
        _, info = env.filter(np.zeros(2))
        if not info["filter_feasible"]:
            terms = CLFCBFQP(env.params).barriers(s.robot, s.obstacle_positions, s.obstacle_velocities,
                                                  s.obstacle_radii)
            alpha = env.params.controller.alpha
            assert worst_condition(info["filter_executed"], terms, alpha) >= worst_condition(np.zeros(2), terms, alpha)
            checked += 1
        _, _, term, trunc, _ = env.step(np.zeros(2, dtype=np.float32))
        if term or trunc:
            break
    assert checked > 0


def test_intervention_penalty():
    plain = SafetyFilter(gym.make("cbf_gym/PaperStatic-v0"))
    penal = SafetyFilter(gym.make("cbf_gym/PaperStatic-v0"), intervention_penalty=0.5)
    for env in (plain, penal):
        env.reset(seed=0)
    action = np.array([1.0, 0.45], dtype=np.float32)
    for _ in range(40):
        _, r0, *_, i0 = plain.step(action)
        _, r1, *_, i1 = penal.step(action)
        assert i0["filter_intervened"] == i1["filter_intervened"]
        assert r1 == pytest.approx(r0 - 0.5 * i0["filter_intervened"])


def test_deterministic_and_reset_between_episodes():
    def run():
        env = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0"), backend="osqp")
        env.action_space.seed(3)
        a = _rollout(env, lambda o: env.action_space.sample(), seed=7, steps=80)
        b = _rollout(env, lambda o: env.action_space.sample(), seed=7, steps=80)
        return a, b

    first, again = run()
    second, _ = run()
    for x, y in zip(first, second, strict=True):
        np.testing.assert_array_equal(x["filter_executed"], y["filter_executed"])
        assert x["filter_status"] == y["filter_status"]
    assert len(again) > 0  # a second episode starts with no memory of the first: counters reset
    assert again[-1].get("filter_episode_interventions", 0) <= len(again)


@pytest.mark.parametrize("backend", ["daqp", "osqp"])
def test_pickles_mid_episode(backend):
    env = SafetyFilter(gym.make("cbf_gym/PaperDynamic-v0"), backend=backend)
    env.reset(seed=0)
    for _ in range(10):
        env.step(np.array([0.8, 0.3], dtype=np.float32))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(10):
        a = env.step(np.array([0.8, -0.2], dtype=np.float32))
        b = clone.step(np.array([0.8, -0.2], dtype=np.float32))
        np.testing.assert_allclose(a[4]["filter_executed"], b[4]["filter_executed"], atol=1e-9)


def test_async_vector_env_runs_filtered_envs():
    envs = gym.vector.AsyncVectorEnv([lambda: SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0")) for _ in range(2)])
    try:
        envs.reset(seed=0)
        for _ in range(5):
            _, _, _, _, infos = envs.step(envs.action_space.sample())
        assert "filter_intervened" in infos
    finally:
        envs.close()


def test_sampled_data_drift_bound():
    p = Params()
    assert sampled_data_drift(p) == pytest.approx(0.5 * 1.5 * np.hypot(2.0, 0.15 * 1.5) * 0.1**2)
    env = SafetyFilter(gym.make("cbf_gym/PaperStatic-v0"))
    assert env.sampled_data and env.margin == 0.0


SKIM = {"start": (-3.0, 0.0, 0.0), "goal": (3.0, 0.0, 0.0), "obstacles": [{"position": (0.0, 3.0), "radius": 0.3}],
        "arena": (-4, 4, -4, 4)}


@pytest.mark.parametrize("action", [(-1.0, 0.3), (-1.0, -1.0), (1.0, 0.2)])
def test_a_policy_that_keeps_pushing_never_gets_through(action):
    """Reversing into a wall while turning, step after step: the held control's second-order drift
    accumulates against a plain CBF (it reaches the wall) but not against the tightened one."""
    def run(sampled_data):
        env = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", **SKIM), sampled_data=sampled_data)
        env.reset(seed=0)
        clear = []
        for _ in range(300):
            _, _, term, trunc, info = env.step(np.array(action, dtype=np.float32))
            assert info["filter_feasible"]
            clear.append(info["min_clearance"])
            if term or trunc:
                break
        return min(clear)

    assert run(True) > 0.01
    assert run(False) < 0.002  # the plain CBF lets the body reach (or touch) the wall


def test_render_overlay_draws_what_the_filter_did_only_near_the_robot():
    def frames(overlay):
        env = SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=2, render_mode="rgb_array"),
                           render_overlay=overlay)
        env.reset(seed=3)
        for _ in range(20):
            env.step(np.array([1.0, 0.3], dtype=np.float32))
        return env, env.render()

    env, on = frames(True)
    _, off = frames(False)
    diff = np.any(on != off, axis=-1)
    assert diff.any()
    path = env.plan_path()
    assert path is not None and path.shape == (env.layer.steps + 1, 2)
    view = env.unwrapped._renderer.view
    s = env.unwrapped.safety_state()
    # the arrows start at the robot: changed pixels include its neighbourhood (the label sits in the corner)
    px, py = view.to_pixel(*s.robot_centre)
    ys, xs = np.nonzero(diff)
    assert np.min(np.hypot(xs - px, ys - py)) < 10
