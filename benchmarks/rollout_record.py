"""Record the default filter's rollouts, or compare two records bit for bit (for changes that must not move them).

``record OUT.npz`` runs the native vector env (64 worlds, levels 0–2, 400 steps, a third of them pushing full speed
ahead) and the single env (levels 1 and 2, 1,500 steps with resets) under the default filter, uniform random
proposals from one seeded generator, and saves the executed inputs, plan kinds, plan clearances and rewards.
``compare A.npz B.npz`` prints, per array, whether the two are identical (``numpy.array_equal``, NaNs equal).
Run each tree with it on ``PYTHONPATH``. Reported, never asserted.

Usage::

    python benchmarks/rollout_record.py record before.npz
    python benchmarks/rollout_record.py compare before.npz after.npz
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import cbf_gym


def record(path: Path) -> None:
    """Write the rollouts to ``path`` (see the module docstring)."""
    out: dict[str, np.ndarray] = {}
    rng = np.random.default_rng(123)
    for level in (0, 1, 2):
        n = 64
        envs = cbf_gym.VectorSafetyFilter(
            gym.make_vec("cbf_gym/UnicycleNav-v0", n, vectorization_mode="vector_entry_point", level=level))
        envs.reset(seed=1000 + level)
        rows: dict[str, list[np.ndarray]] = {"u": [], "k": [], "c": [], "r": []}
        for i in range(400):
            a = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
            if i % 3 == 0:
                a[:, 0] = 1.0  # full speed ahead: more interventions and searches
            _, r, _, _, _ = envs.step(a)
            res = envs.engine.result
            rows["u"].append(res.u.copy())
            rows["k"].append(res.kind.copy())
            rows["c"].append(res.clearance.copy())
            rows["r"].append(np.asarray(r))
        for key, vals in rows.items():
            out[f"v{level}_{key}"] = np.array(vals)
    for level in (1, 2):
        env = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=level))
        env.reset(seed=7)
        steps = []
        for _ in range(1500):
            _, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            steps.append(np.r_[info["filter_executed"], info["filter_plan_clearance"], r])
            if term or trunc:
                env.reset()
        out[f"s{level}"] = np.array(steps)
    np.savez(path, **out)
    print(f"saved {path}: " + ", ".join(f"{k} {v.shape}" for k, v in out.items()))


def compare(a: Path, b: Path) -> None:
    """Print whether each array of two records is identical."""
    x, y = np.load(a), np.load(b)
    for key in x.files:
        same = key in y.files and np.array_equal(x[key], y[key], equal_nan=True)
        print(f"{key}: {'identical' if same else 'DIFFERENT'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    sub.add_parser("record").add_argument("out", type=Path)
    cmp = sub.add_parser("compare")
    cmp.add_argument("a", type=Path)
    cmp.add_argument("b", type=Path)
    args = parser.parse_args()
    if args.cmd == "record":
        record(args.out)
    else:
        compare(args.a, args.b)


if __name__ == "__main__":
    main()
