"""Where a filtered step's time goes: the engine's compiled stages against the rest, N worlds and one.

* ``vector``: the native vector env (N = 256) under ``VectorSafetyFilter`` (the default filter, and ``horizon=0``),
  uniform random proposals: the whole step and the time inside the one-step kernel and the layer's kernel
  (``onestep_kernel``, ``decide_kernel``, timed by wrapping the names the engine calls) [µs per N-world step], and
  the share of each plan kind.
* ``single``: one env, level 2, default filter: the median step bare, filtered, and filtered with the engine's
  ``step`` replaced by its last result (what the faces' Python costs without the kernels) [µs].

Rounds are interleaved; medians over rounds. Reported, never asserted.

Usage::

    python benchmarks/engine_split.py [--rounds 3] [--levels 1 2] [--n 256]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import cbf_gym
import cbf_gym.control.engine as engine_module
from cbf_gym.control.horizon_kernels import PLAN_KINDS


def _timed(name: str, fn: Callable[..., Any], sink: dict[str, float]) -> Callable[..., Any]:
    def wrapper(*args: Any) -> Any:
        t = time.perf_counter()
        out = fn(*args)
        sink[name] += time.perf_counter() - t
        return out
    return wrapper


def vector_split(level: int, n: int, horizon: float | None, steps: int = 300) -> dict[str, Any]:
    """Per-step times [µs] of N worlds and the plan kinds' shares (uniform random proposals, seed 0)."""
    sink = {"onestep": 0.0, "decide": 0.0}
    saved = engine_module.onestep_kernel, engine_module.decide_kernel
    engine_module.onestep_kernel = _timed("onestep", saved[0], sink)
    engine_module.decide_kernel = _timed("decide", saved[1], sink)
    try:
        envs = gym.make_vec("cbf_gym/UnicycleNav-v0", n, vectorization_mode="vector_entry_point", level=level)
        envs = cbf_gym.VectorSafetyFilter(envs, **({} if horizon is None else {"horizon": horizon}))
        envs.reset(seed=0)
        rng = np.random.default_rng(0)
        for _ in range(30):
            envs.step(rng.uniform(-1, 1, (n, 2)))
        sink.update(onestep=0.0, decide=0.0)
        kinds = np.zeros(len(PLAN_KINDS))
        t = time.perf_counter()
        for _ in range(steps):
            envs.step(rng.uniform(-1, 1, (n, 2)))
            kinds += np.bincount(envs.engine.result.kind, minlength=len(PLAN_KINDS))
        total = time.perf_counter() - t
    finally:
        engine_module.onestep_kernel, engine_module.decide_kernel = saved
    out: dict[str, Any] = {"step_us": total / steps * 1e6, "onestep_us": sink["onestep"] / steps * 1e6,
                           "decide_us": sink["decide"] / steps * 1e6, "robot_steps_per_s": n * steps / total}
    if horizon is None:
        out.update({f"share_{k}": float(v) for k, v in zip(PLAN_KINDS, kinds / kinds.sum(), strict=True)})
    return out


def _median_step(env: gym.Env[Any, Any], steps: int, rng: np.random.Generator) -> float:
    env.reset(seed=0)
    times = []
    for a in rng.uniform(-1, 1, (steps, 2)).astype(np.float32):
        t = time.perf_counter()
        _, _, term, trunc, _ = env.step(a)
        times.append(time.perf_counter() - t)
        if term or trunc:
            env.reset()
    return float(np.median(times[500:])) * 1e6


def single_split(level: int = 2, steps: int = 8000) -> dict[str, float]:
    """Median step [µs]: bare, default filter, and the filter with the engine's step replaced by its last result."""
    rng = np.random.default_rng(0)
    bare = gym.make("cbf_gym/UnicycleNav-v0", level=level)
    filt = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=level))
    stub = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=level))
    stub.reset(seed=0)
    stub.step(np.zeros(2, dtype=np.float32))
    last = stub.engine.result
    stub.engine.step = lambda *a, **k: last  # type: ignore[method-assign]
    out = {"bare_us": _median_step(bare, steps, rng), "filtered_us": _median_step(filt, steps, rng),
           "filtered_without_kernels_us": _median_step(stub, steps, rng)}
    out["engine_us"] = out["filtered_us"] - out["filtered_without_kernels_us"]
    out["faces_python_us"] = out["filtered_without_kernels_us"] - out["bare_us"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--levels", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--n", type=int, default=256)
    args = parser.parse_args()
    rows: dict[str, list[dict[str, Any]]] = {}
    for _ in range(args.rounds):
        for level in args.levels:
            for label, horizon in (("default", None), ("one-step", 0.0)):
                rows.setdefault(f"vector L{level} N={args.n} {label}", []).append(
                    vector_split(level, args.n, horizon))
        rows.setdefault("single L2 default", []).append(single_split())
    print(f"medians of {args.rounds} interleaved rounds")
    for name, runs in rows.items():
        med = {k: float(np.median([r[k] for r in runs])) for k in runs[0]}
        print(f"{name}: " + ", ".join(f"{k} {v:.4g}" for k, v in med.items()))


if __name__ == "__main__":
    main()
