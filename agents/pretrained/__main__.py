"""List, package and retrain the pretrained agents.

Usage::

    python -m agents.pretrained --list
    python -m agents.pretrained --retrain NAME [--out runs/pretrained/NAME]     # the manifest's command, evaluated
    python -m agents.pretrained --package NAME --run RUN_DIR --record RECORD.json --command "python -m agents.train ..."

``--retrain`` runs the manifest's training command (into ``--out``), evaluates the result with the manifest's
``agents.collect`` protocol and rewrites ``NAME.zip`` and ``NAME.manifest.json`` here. ``--package`` ships a run
trained by hand, with its ``agents.collect`` record (``records/<run>.json``) as the evaluation figures.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from agents.pretrained import DIR, SUFFIX, manifest, sha256

EVAL_KEYS = ("episodes", "success_rate", "collision_rate", "intervention_rate", "mean_correction", "mean_return",
             "mean_time_to_goal", "cost_per_episode")
TRAIN_KEYS = ("train_steps", "train_collisions", "train_intervention_rate", "wall_time_s",
              "lagrangian_lambda_final")
PREFIX = "python -m agents.train "


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=DIR, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def package(name: str, run_dir: Path, record: dict[str, Any], command: str, git_commit: str | None = None,
            git_dirty: Sequence[str] | None = None, notes: str = "") -> Path:
    """Save ``run_dir/model.zip`` here as ``NAME.zip`` and write its manifest.

    Args:
        name: The model's name (letters, digits, ``_``, ``-``).
        run_dir: A finished ``agents.train`` run.
        record: Its ``agents.collect`` record (evaluation figures and training totals).
        command: The ``python -m agents.train ...`` command that trained it.
        git_commit: The commit it was trained at (``None``: the current ``HEAD``).
        git_dirty: Files that differed from that commit when it was trained (``None``: ``git status`` now).
        notes: Free text for the manifest.

    Returns:
        The manifest's path.
    """
    import stable_baselines3 as sb3

    if not name.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"pretrained model name must be letters, digits, _ or -, got {name!r}")
    if not command.startswith(PREFIX):
        raise ValueError(f"--command must start with {PREFIX!r}, got {command!r}")
    config = yaml.safe_load((run_dir / "config.yaml").read_text())
    model = getattr(sb3, config["algo"].upper()).load(run_dir / "model.zip", device="cpu")
    target = DIR / f"{name}.zip"
    model.save(target)  # SB3's own zip (the optimiser state included: SB3 loads nothing less)
    if git_dirty is None:
        git_dirty = [line[3:] for line in _git("status", "--porcelain", "cbf_gym", "agents").splitlines()]
    data = {
        "name": name, "algo": config["algo"], "notes": notes,
        "command": command, "config": config,
        "git_commit": git_commit or _git("rev-parse", "HEAD"), "git_dirty": list(git_dirty),
        "observation_shape": list(model.observation_space.shape), "action_shape": list(model.action_space.shape),
        "evaluation": {"protocol": record.get("eval_protocol"),
                       **{k: {m: v.get(m) for m in EVAL_KEYS} for k, v in record["eval"].items()}},
        "training": {k: record.get(k) for k in TRAIN_KEYS if k in record},
        "sha256": sha256(target), "size_bytes": target.stat().st_size,
    }
    path = DIR / f"{name}{SUFFIX}"
    path.write_text(json.dumps(data, indent=1) + "\n")
    return path


def retrain(name: str, out: Path | None = None) -> Path:
    """Train ``name`` again with its manifest's command, evaluate it as before and ship the result."""
    from agents.collect import record_from_run
    from agents.train import main as train_main

    info = manifest(name)
    argv = shlex.split(info["command"][len(PREFIX):])
    out = out or Path("runs") / "pretrained" / name
    if "--out" in argv:
        argv[argv.index("--out") + 1] = str(out)
    else:
        argv += ["--out", str(out)]
    if train_main(argv) != 0:
        raise RuntimeError(f"training {name} failed")
    protocol = info["evaluation"].get("protocol") or {"episodes": 100, "seed": 50_000, "levels": [1]}
    record = record_from_run(out, protocol["episodes"], protocol["seed"], protocol["levels"])
    return package(name, out, record, info["command"], notes=info.get("notes", ""))


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m agents.pretrained", description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--list", action="store_true", help="print the shipped models' names")
    group.add_argument("--retrain", metavar="NAME", help="reproduce a model with its manifest's command")
    group.add_argument("--package", metavar="NAME", help="ship a finished run as NAME")
    parser.add_argument("--out", type=Path, default=None, help="--retrain: the training folder")
    parser.add_argument("--run", type=Path, default=None, help="--package: the agents.train run folder")
    parser.add_argument("--record", type=Path, default=None, help="--package: its agents.collect record JSON")
    parser.add_argument("--command", default=None, help="--package: the agents.train command that trained it")
    parser.add_argument("--commit", default=None, help="--package: the git commit it was trained at")
    parser.add_argument("--dirty", nargs="*", default=None, help="--package: files dirty at training time")
    parser.add_argument("--notes", default="")
    args = parser.parse_args(argv)
    from agents.pretrained import available

    try:
        if args.list:
            print("\n".join(available()))
            return 0
        if args.retrain:
            print(f"wrote {retrain(args.retrain, args.out)}")
            return 0
        if args.run is None or args.record is None or args.command is None:
            raise ValueError("--package needs --run, --record and --command")
        record = json.loads(args.record.read_text())
        path = package(args.package, args.run, record, args.command, args.commit, args.dirty, args.notes)
        print(f"wrote {path}")
    except ValueError as exc:
        parser.exit(2, f"error: {exc}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
