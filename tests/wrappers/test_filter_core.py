"""Both filter faces resolve and validate their keywords in one place (cbf_gym.wrappers.filter_core)."""

from __future__ import annotations

import gymnasium as gym
import pytest

import cbf_gym
from cbf_gym.params import Params
from cbf_gym.wrappers.filter_core import filter_params

BAD = [({"barrier": "hocbf"}, ValueError, "barrier"), ({"on_infeasible": "ignore"}, ValueError, "on_infeasible"),
       ({"intervention_penalty": -1.0}, ValueError, "intervention_penalty"), ({"margin": float("nan")}, ValueError,
                                                                              "margin"),
       ({"horizon": True}, TypeError, "horizon"), ({"params": "paper"}, TypeError, "params"),
       ({"alpha": -1.0}, ValueError, "alpha")]


@pytest.mark.parametrize(("kwargs", "error", "name"), BAD)
def test_both_faces_refuse_the_same_bad_keyword_naming_it(kwargs: dict, error: type, name: str) -> None:
    with pytest.raises(error, match=name):
        cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0"), **kwargs)
    envs = gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(error, match=name):
        cbf_gym.VectorSafetyFilter(envs, **kwargs)


def test_both_faces_resolve_the_same_parameters() -> None:
    kwargs = {"alpha": 2.0, "intervention_threshold": 0.05, "horizon": 1.5}
    single = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0"), **kwargs)
    vector = cbf_gym.VectorSafetyFilter(gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=2,
                                                     vectorization_mode="vector_entry_point"), **kwargs)
    assert single.params == vector.params == filter_params(Params(), **kwargs)
    assert single.params.controller.alpha == 2.0 and single.params.horizon.horizon == 1.5
    assert single.layer is not None and vector.layer is not None and vector.layer.n == 2 and vector.layer.steps == 15


def test_horizon_zero_builds_no_layer() -> None:
    single = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0"), horizon=0)
    assert single.layer is None and single.engine.layer is None
