"""Pretrained agents shipped with the package: small SB3 MLPs, each with a manifest, to evaluate without training.

Every model ``NAME`` is two files here: ``NAME.zip`` (the SB3 model) and ``NAME.manifest.json``: the run's
``config.yaml`` (``config``), the git commit it was trained at (``git_commit``, with ``git_dirty``: the files that
differed from it), the command that trained it (``command``), its evaluation figures (``evaluation``: the
``agents.collect`` protocol, keys ``L<level>/<on|off>``), the observation and action shapes it was trained on, and
the zip's ``sha256``. ``python -m agents.pretrained --retrain NAME`` reproduces a model with its one command.

Example:
    >>> "ppo_residual_l1" in available()
    True
    >>> manifest("ppo_residual_l1")["config"]["algo"]
    'ppo'

From the command line: ``python -m agents.evaluate --env cbf_gym/UnicycleNav-v0 --policy pretrained:NAME``
(the env is built as the model was trained: residual controller, filter feedback); from Python::

    model = load("ppo_residual_l1")
    env = make_env("ppo_residual_l1")          # filter on, level 1, as trained
    check_env("ppo_residual_l1", env)          # raises if the observation layout changed: retrain
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import gymnasium as gym

__all__ = ["DIR", "PREFIX", "ObservationLayoutError", "available", "check_env", "env_args", "load", "make_env",
           "manifest", "model_path", "sha256"]

DIR = Path(__file__).parent
PREFIX = "pretrained:"
SUFFIX = ".manifest.json"


class ObservationLayoutError(ValueError):
    """The env's observations no longer have the shape a pretrained model was trained on."""


def available() -> list[str]:
    """The names of the shipped models (those with both a manifest and a zip), sorted."""
    return sorted(p.name[: -len(SUFFIX)] for p in DIR.glob(f"*{SUFFIX}")
                  if (DIR / f"{p.name[: -len(SUFFIX)]}.zip").is_file())


def _check_name(name: str) -> None:
    if name not in available():
        raise ValueError(f"no pretrained model {name!r}; available: {available()}")


def manifest(name: str) -> dict[str, Any]:
    """The manifest of model ``name``.

    Raises:
        ValueError: If no such model ships.
    """
    _check_name(name)
    data: dict[str, Any] = json.loads((DIR / f"{name}{SUFFIX}").read_text())
    return data


def model_path(name: str) -> Path:
    """The zip of model ``name``."""
    _check_name(name)
    return DIR / f"{name}.zip"


def sha256(path: Path) -> str:
    """The hex SHA-256 of a file."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def env_args(name: str, filtered: bool | None = None, level: int | None = None) -> dict[str, Any]:
    """:func:`agents.factory.make_env` keyword arguments that rebuild model ``name``'s training env.

    Args:
        name: A shipped model.
        filtered: Override the filter (``None``: as trained).
        level: Override the env's level (``None``: as trained).
    """
    from agents.residual import residual_kwargs

    config = manifest(name)["config"]
    filtered = bool(config["filter"]) if filtered is None else filtered
    horizon = config.get("horizon")
    env_kwargs = dict(config.get("env_kwargs") or {})
    if level is not None:
        env_kwargs["level"] = level
    return {"env_id": config["env"], "filtered": filtered, "env_kwargs": env_kwargs,
            "filter_kwargs": {"horizon": float(horizon)} if filtered and horizon is not None else None,
            "feedback_kwargs": {"observe_filter": bool(config.get("observe_filter"))},
            "residual": residual_kwargs(config)}


def make_env(name: str, filtered: bool | None = None, level: int | None = None,
             **env_kwargs: Any) -> gym.Env[Any, Any]:
    """The env model ``name`` was trained on (see :func:`env_args`), extra ``gym.make`` kwargs merged in."""
    from agents.factory import make_env as _make_env

    args = env_args(name, filtered, level)
    args["env_kwargs"] = {**args["env_kwargs"], **env_kwargs}
    return _make_env(args.pop("env_id"), **args)


def check_env(name: str, env: gym.Env[Any, Any]) -> None:
    """Raise :class:`ObservationLayoutError`, saying to retrain, if ``env``'s observations differ from training's.

    Raises:
        ObservationLayoutError: If the observation shape saved in the manifest differs from ``env``'s.
    """
    want = tuple(manifest(name)["observation_shape"])
    have = tuple(env.observation_space.shape or ())
    if want != have:
        raise ObservationLayoutError(
            f"pretrained model {name!r} was trained on observations of shape {want} but this env gives {have}: "
            f"the observation layout changed since it was trained (commit {manifest(name)['git_commit'][:10]}). "
            f"Retrain it: python -m agents.pretrained --retrain {name}")


def load(name: str, verify: bool = True) -> Any:
    """Load model ``name`` (an SB3 ``PPO``/``SAC``/``TD3`` on the CPU).

    Args:
        name: A shipped model (:func:`available`).
        verify: Check the zip's SHA-256 against the manifest.

    Raises:
        ValueError: For an unknown name or a zip whose SHA-256 is not the manifest's.
    """
    import stable_baselines3 as sb3

    info = manifest(name)
    path = model_path(name)
    if verify and sha256(path) != info["sha256"]:
        raise ValueError(f"pretrained model {name!r}: {path.name} does not match its manifest's sha256; "
                         f"reinstall the package or retrain: python -m agents.pretrained --retrain {name}")
    return getattr(sb3, info["config"]["algo"].upper()).load(path, device="cpu")
