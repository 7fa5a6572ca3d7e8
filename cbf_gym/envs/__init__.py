"""Gymnasium environments of cbf-gym and their registration.

``import cbf_gym`` calls :func:`register_envs`, after which ``gym.make("cbf_gym/<Name>-v0")`` works;
``gym.make("cbf_gym:cbf_gym/<Name>-v0")`` imports the package (and so registers) by itself.

========================  =============================================================
id                        scene
========================  =============================================================
cbf_gym/PaperStatic-v0    the paper's static scenario (two static discs), open
cbf_gym/PaperDynamic-v0   the paper's dynamic scenario (two discs on segments), open
cbf_gym/UnicycleNav-v0    seeded random scenes in an 8 × 8 m walled arena, level 1
========================  =============================================================

Every id has ``max_episode_steps`` = ``SimParams().max_steps`` (t_max / dt = 300), overridable with
``gym.make(..., max_episode_steps=n)``; constructor arguments pass through ``gym.make`` as keywords.
"""

from __future__ import annotations

import gymnasium as gym

from cbf_gym.envs.unicycle_nav import UnicycleNavEnv
from cbf_gym.params import SimParams

__all__ = ["ENV_IDS", "UnicycleNavEnv", "register_envs"]

_ENTRY_POINT = "cbf_gym.envs.unicycle_nav:UnicycleNavEnv"
ENV_IDS: dict[str, dict[str, object]] = {
    "cbf_gym/PaperStatic-v0": {"scenario": "static"},
    "cbf_gym/PaperDynamic-v0": {"scenario": "dynamic"},
    "cbf_gym/UnicycleNav-v0": {"scenario": "random"},  # level 1 by default
}


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` with Gymnasium (idempotent: known ids are skipped)."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point=_ENTRY_POINT, kwargs=dict(kwargs),
                     max_episode_steps=SimParams().max_steps)
