"""The engine at N = 1 (SafetyFilter's default path) against the numpy oracle of the one-step filter, on rollouts."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from oracles.batched_fallback import FALLBACK_NAMES
from oracles.batched_filter import BatchedCBFQP
from oracles.faces import engine_step

import cbf_gym  # noqa: F401
from cbf_gym import SafetyBatch, SafetyFilter
from cbf_gym.control.engine import FilterEngine


@pytest.mark.parametrize(("level", "kwargs"), [(0, {}), (1, {"barrier": "traditional", "margin": 0.05}),
                                               (2, {}), (2, {"sampled_data": False})])
def test_engine_equals_the_numpy_oracle_and_safety_filter(level: int, kwargs: dict) -> None:
    env = gym.make("cbf_gym/UnicycleNav-v0", level=level)
    single = SafetyFilter(env, horizon=0, **kwargs)
    engine = FilterEngine(single.params, 1, **kwargs)
    batched = BatchedCBFQP(single.params, **kwargs)
    single.reset(seed=level)
    rng = np.random.default_rng(level)
    seen = {"shortcut": 0, "qp": 0, "maximin": 0}
    for _ in range(300):
        a = rng.uniform(-1.2, 1.2, 2)
        if rng.random() < 0.3:
            a[0] = 1.0
        s = single.unwrapped.safety_state()
        u = np.clip(a, -1, 1) * batched.u_max
        uu, ok, shortcut, fallback, active, min_h = engine_step(engine, s, u)
        ref = batched.solve(SafetyBatch.stack([s]), u[None])
        _, info = single.filter(a)
        np.testing.assert_allclose(uu, ref.u[0], atol=1e-9, rtol=0)
        assert ok == bool(ref.ok[0]) == info["filter_feasible"]
        assert shortcut == bool(ref.shortcut[0])
        assert fallback == FALLBACK_NAMES[ref.fallback[0]] == info["filter_fallback"]
        assert min_h == pytest.approx(float(ref.min_h[0]), abs=1e-12)
        np.testing.assert_array_equal(uu, info["filter_executed"])  # SafetyFilter's default path is this engine
        if ok:
            assert active == tuple(np.flatnonzero(ref.active[0]).tolist()) == info["filter_active"]
        seen["maximin" if fallback == "maximin" else "shortcut" if shortcut else "qp"] += 1
        _, _, terminated, truncated, _ = single.step(a)
        if terminated or truncated:
            single.reset(seed=int(rng.integers(1 << 30)))
    assert seen["shortcut"] > 0 and seen["qp"] > 0
