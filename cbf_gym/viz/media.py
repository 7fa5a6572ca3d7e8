"""Animations of rollouts (GIF/MP4 through imageio), from the environment's ``rgb_array`` frames.

Needs the ``render`` extra (matplotlib, imageio, pillow).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

__all__ = ["record_rollout"]


def record_rollout(
    env: gym.Env[Any, Any],
    policy: Callable[[Any], NDArray[np.float32]],
    path: str | Path,
    seed: int = 0,
    max_steps: int = 300,
    every: int = 2,
) -> int:
    """Roll ``policy`` out in ``env`` (made with ``render_mode="rgb_array"``) and write an animation.

    Args:
        env: The env to record.
        policy: Maps an observation to an action.
        path: Output file; the suffix picks the format (``.gif`` or ``.mp4``).
        seed: Reset seed.
        max_steps: Step limit.
        every: Keep every ``every``-th frame.

    Returns:
        The number of frames written.
    """
    import imageio.v3 as iio

    if env.render_mode != "rgb_array":
        raise ValueError(f"env must be made with render_mode='rgb_array', got {env.render_mode!r}")
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    for k in range(max_steps):
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        if k % every == every - 1 or terminated or truncated:
            frames.append(env.render())
        if terminated or truncated:
            break
    fps = float(env.metadata.get("render_fps", 10)) / every
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gif":
        iio.imwrite(path, np.stack(frames), duration=1000.0 / fps, loop=0)
    else:
        iio.imwrite(path, np.stack(frames), fps=fps)
    return len(frames)
