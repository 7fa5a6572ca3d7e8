"""StepInfo: a dict whose deep copy is equal and independent, the short way."""

from __future__ import annotations

import copy
import json
import pickle

import gymnasium as gym
import numpy as np

import cbf_gym
from cbf_gym.core.step_info import StepInfo


def test_deepcopy_is_equal_and_independent_where_values_can_change() -> None:
    nested = {"r": 1.0, "l": [1, 2]}
    info = StepInfo(cost=0.0, ok=True, name="solved", active=(0, 2), arr=np.array([1.0, 2.0]), episode=nested,
                    obj=[np.zeros(2)], scalar=np.float64(3.0))
    clone = copy.deepcopy(info)
    assert type(clone) is StepInfo and clone.keys() == info.keys()
    for key in ("cost", "ok", "name", "active", "scalar"):
        assert clone[key] == info[key]
    np.testing.assert_array_equal(clone["arr"], info["arr"])
    assert clone["arr"] is not info["arr"] and clone["episode"] is not nested and clone["obj"] is not info["obj"]
    clone["arr"][0] = 9.0
    clone["episode"]["l"].append(3)
    clone["obj"][0][0] = 5.0
    assert info["arr"][0] == 1.0 and nested["l"] == [1, 2] and info["obj"][0][0] == 0.0
    # a list of infos (what SB3's DummyVecEnv copies) sharing one object keeps the sharing, as deepcopy does
    twice = copy.deepcopy([info, info])
    assert twice[0] is twice[1]


def test_it_is_a_plain_dict_to_every_consumer() -> None:
    info = StepInfo(cost=1.0, collision=True)
    assert isinstance(info, dict) and info == {"cost": 1.0, "collision": True}
    assert json.loads(json.dumps(info)) == info
    assert pickle.loads(pickle.dumps(info)) == info


def test_env_and_filter_infos_are_step_infos() -> None:
    env = gym.make("cbf_gym/UnicycleNav-v0")
    _, info = env.reset(seed=0)
    assert type(info) is StepInfo
    assert type(env.step(env.action_space.sample())[4]) is StepInfo
    filt = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0"))
    filt.reset(seed=0)
    info = filt.step(filt.action_space.sample())[4]
    assert type(info) is StepInfo and "filter_executed" in info
    clone = copy.deepcopy(info)
    np.testing.assert_array_equal(clone["filter_executed"], info["filter_executed"])
    assert clone["filter_executed"] is not info["filter_executed"]
