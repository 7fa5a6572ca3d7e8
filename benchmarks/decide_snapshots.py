"""The horizon layer's kernel alone, on fixed inputs: record its calls once, then time (and check) any tree on them.

A step benchmark of the vector filter mixes the layer's kernel with the env, the one-step kernel and the face, and on
a shared machine its rounds spread 10–30 %. For work on :func:`~cbf_gym.control.horizon_kernels.decide_kernel`
itself this records the kernel's arguments (copies) at every ``--every``-th step of a ``VectorSafetyFilter`` run
(the native env, N worlds, uniform random proposals, a fixed seed), then replays them: each snapshot is run
``--reps`` times on fresh copies and its fastest run kept (the minimum is what contention cannot lower), and the sum
over snapshots is reported [µs per N-world step]. ``--save`` writes every array the kernel wrote; ``--compare``
checks another run's arrays against them bit for bit (an exact change leaves 0 differing). Run the replay with
``PYTHONPATH`` at each tree to compare two trees on the same inputs. Reported, never asserted.

Usage::

    python benchmarks/decide_snapshots.py record --level 2 --out /tmp/l2.pkl [--n 256 --steps 400 --every 10]
    python benchmarks/decide_snapshots.py replay /tmp/l2.pkl [--reps 15] [--save REF.pkl | --compare REF.pkl]
"""

from __future__ import annotations

import argparse
import pickle
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import cbf_gym
import cbf_gym.control.engine as engine_module


def _copy(args: list[Any]) -> list[Any]:
    return [a.copy() if isinstance(a, np.ndarray) else a for a in args]


def record(level: int, n: int, steps: int, every: int, seed: int, out: Path) -> None:
    """Run the default filter and keep the layer kernel's arguments at every ``every``-th step."""
    envs = gym.make_vec("cbf_gym/UnicycleNav-v0", n, vectorization_mode="vector_entry_point", level=level)
    filt = cbf_gym.VectorSafetyFilter(envs)
    filt.reset(seed=seed)
    rng = np.random.default_rng(seed)
    snaps: list[list[Any]] = []
    kernel = engine_module.decide_kernel

    def capture(*args: Any) -> Any:
        if capture.calls % every == 0:  # type: ignore[attr-defined]
            snaps.append(_copy(list(args)))
        capture.calls += 1  # type: ignore[attr-defined]
        return kernel(*args)

    capture.calls = 0  # type: ignore[attr-defined]
    engine_module.decide_kernel = capture
    try:
        for _ in range(steps):
            filt.step(rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32))
    finally:
        engine_module.decide_kernel = kernel
    out.write_bytes(pickle.dumps({"level": level, "n": n, "seed": seed, "snapshots": snaps}))
    print(f"recorded {len(snaps)} calls (level {level}, N = {n}, seed {seed}) to {out}")


def replay(path: Path, reps: int, save: Path | None, compare: Path | None) -> None:
    """Time the kernel on the recorded calls; optionally save or compare what it wrote."""
    from cbf_gym.control.horizon_kernels import decide_kernel

    data = pickle.loads(path.read_bytes())
    snaps = data["snapshots"]
    total, outputs = 0.0, []
    for snap in snaps:
        best = np.inf
        for _ in range(reps):
            args = _copy(snap)
            t = time.perf_counter()
            decide_kernel(*args)
            best = min(best, time.perf_counter() - t)
        total += best
        outputs.append([a for a in args if isinstance(a, np.ndarray) and a.dtype.kind != "V"])
    print(f"level {data['level']}, N = {data['n']}: decide_kernel {total / len(snaps) * 1e6:.0f} µs per step "
          f"(fastest of {reps} per call, {len(snaps)} calls)")
    if save is not None:
        save.write_bytes(pickle.dumps(outputs))
    if compare is not None:
        ref = pickle.loads(compare.read_bytes())
        differing = sum(not np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")
                        for got, want in zip(outputs, ref, strict=True) for a, b in zip(got, want, strict=True))
        print(f"arrays differing from {compare}: {differing}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record")
    rec.add_argument("--level", type=int, default=2)
    rec.add_argument("--n", type=int, default=256)
    rec.add_argument("--steps", type=int, default=400)
    rec.add_argument("--every", type=int, default=10)
    rec.add_argument("--seed", type=int, default=0)
    rec.add_argument("--out", type=Path, required=True)
    rep = sub.add_parser("replay")
    rep.add_argument("path", type=Path)
    rep.add_argument("--reps", type=int, default=15)
    rep.add_argument("--save", type=Path, default=None)
    rep.add_argument("--compare", type=Path, default=None)
    args = parser.parse_args()
    if args.command == "record":
        record(args.level, args.n, args.steps, args.every, args.seed, args.out)
    else:
        replay(args.path, args.reps, args.save, args.compare)


if __name__ == "__main__":
    main()
