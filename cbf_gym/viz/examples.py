"""Example pictures of an intervention study, for the documentation (``docs/scripts/intervention_figures.py``).

A greedy goal-seeker (it steers straight at the goal and ignores every obstacle) drives a filtered env through
Gymnasium's public API; the filter does all of the avoiding, so its interventions show clearly. The four figures of
:mod:`cbf_gym.viz.intervention_figures` are drawn from the logged steps, and ``filter_overlay.png`` shows a few
rendered frames with :func:`cbf_gym.viz.overlay.draw_filter_overlay` on them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from cbf_gym.safety_state import SafetyState
from cbf_gym.viz.intervention_figures import save_intervention_figures
from cbf_gym.viz.interventions import InterventionLog
from cbf_gym.viz.overlay import draw_filter_overlay

__all__ = ["greedy_action", "intervention_examples"]


def greedy_action(state: SafetyState) -> NDArray[np.float32]:
    """Normalised (v, ω) in [-1, 1] that head straight for the goal, blind to obstacles.

    Example:
        >>> import numpy as np
        >>> s = SafetyState(time=0.0, robot=np.zeros(3), goal=np.array([3.0, 0.0, 0.0]), robot_radius=0.25,
        ...                 lookahead=0.15, obstacle_positions=np.zeros((0, 2)), obstacle_velocities=np.zeros((0, 2)),
        ...                 obstacle_radii=np.zeros(0), previous_action=np.zeros(2), walls=None,
        ...                 v_max=2.0, omega_max=1.5, dt=0.1)
        >>> greedy_action(s).tolist()
        [1.0, 0.0]
    """
    x, y, th = state.robot.tolist()
    gx, gy = float(state.goal[0]), float(state.goal[1])
    err = (math.atan2(gy - y, gx - x) - th + math.pi) % (2.0 * math.pi) - math.pi
    dist = math.hypot(gx - x, gy - y)
    v = max(math.cos(err), 0.0) * min(1.0, dist / 1.0)
    return np.array([v, float(np.clip(2.0 * err, -1.0, 1.0))], dtype=np.float32)


def intervention_examples(
    out_dir: str | Path,
    env_id: str = "cbf_gym/SafeUnicycleNav-v0",
    episodes: int = 6,
    seed: int = 0,
    env_kwargs: Mapping[str, Any] | None = None,
    frames: int = 3,
) -> dict[str, Path]:
    """Roll the greedy goal-seeker out in a filtered env and write the example pictures.

    Args:
        out_dir: Output folder (created if missing).
        env_id: A filtered id (one whose info has the ``filter_*`` keys), e.g. a ``Safe`` id.
        episodes: Episodes to roll out (episode i is reset with seed ``seed + i``).
        seed: Seed of the first episode.
        env_kwargs: Passed to ``gym.make`` (default ``{"level": 2}``: moving obstacles).
        frames: Overlaid frames in ``filter_overlay.png`` (side by side; from the first episodes, one each: the
            first step after 1 s with an active barrier row and a correction of at least 0.5).

    Returns:
        ``{name: path}``: the four figures and ``"filter_overlay"``.
    """
    from PIL import Image  # lazy: only pictures need Pillow

    kwargs = {"level": 2} if env_kwargs is None else dict(env_kwargs)
    env = gym.make(env_id, render_mode="rgb_array", **kwargs)
    log = InterventionLog()
    shots: list[NDArray[np.uint8]] = []
    for i in range(episodes):
        env.reset(seed=seed + i)
        shot = False
        done = False
        while not done:
            state = env.unwrapped.safety_state()
            _, _, terminated, truncated, info = env.step(greedy_action(state))
            done = terminated or truncated
            log.add(state, info, episode=i)
            if (not shot and len(shots) < frames and state.time >= 1.0 and info.get("filter_active")
                    and info.get("filter_correction", 0.0) >= 0.5):
                frame = env.render()
                view = env.unwrapped._renderer.view  # the env's renderer, built by render()
                shots.append(draw_filter_overlay(frame, view, info, env.unwrapped.safety_state()))
                shot = True
    env.close()
    out = Path(out_dir)
    paths = save_intervention_figures(log.records, out)
    if shots:
        gap = np.full((shots[0].shape[0], 8, 3), 255, dtype=np.uint8)
        strip = np.concatenate([x for shot in shots for x in (shot, gap)][:-1], axis=1)
        paths["filter_overlay"] = out / "filter_overlay.png"
        Image.fromarray(strip).save(paths["filter_overlay"])
    return paths
