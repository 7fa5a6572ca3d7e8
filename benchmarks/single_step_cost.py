"""Where a filtered single-env step's time goes, and what it pays to *call* its two kernels before any arithmetic.

* ``split``: a level-2 ``SafetyFilter`` and a bare env stepped alternately on the same uniform random proposals,
  with a timer around each part of the filtered step (``SafetyFilter.filter``, ``FilterEngine.step``, the two
  kernels, the inner env's ``step``; each timer adds ≈ 0.3 µs): medians [µs] over ``--steps`` steps.
* ``calls``: the arguments of the one-step kernel and of the layer's kernel at one level-2 step, captured, then
  timed, interleaved round by round in one process: each kernel on those arguments; the layer's kernel on the same
  world marked not live (no prediction, no plan: its fixed cost of dispatch, scratch and bookkeeping); a trivial
  compiled function taking 1 and 42 float arrays (numba's cost per array argument). Medians of per-round medians.

Reported, never asserted.

Usage::

    python benchmarks/single_step_cost.py [--steps 20000] [--rounds 40] [--calls 500]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from numba import njit

import cbf_gym
import cbf_gym.control.engine as engine_module


@njit(cache=True)
def _trivial(*arrays: Any) -> int:
    return len(arrays)


def _captured() -> tuple[list[Any], list[Any]]:
    """The (one-step, layer) kernels' arguments at the first level-2 filtered step (copies of the arrays)."""
    env = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=2))
    env.reset(seed=0)
    got: dict[str, list[Any]] = {}
    onestep, decide = engine_module.onestep_kernel, engine_module.decide_kernel

    def keep(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any) -> Any:
            got[name] = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
            return fn(*args)
        return call

    engine_module.onestep_kernel, engine_module.decide_kernel = keep("onestep", onestep), keep("decide", decide)
    try:
        env.step(np.zeros(2, dtype=np.float32))
    finally:
        engine_module.onestep_kernel, engine_module.decide_kernel = onestep, decide
    return got["onestep"], got["decide"]


def split(steps: int) -> None:
    """Median time of each part of a level-2 filtered step, and of a bare step alternated with it [µs]."""
    env = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=2))
    bare = gym.make("cbf_gym/UnicycleNav-v0", level=2)
    parts: dict[str, list[int]] = {}

    def timed(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any, **kwargs: Any) -> Any:
            t = time.perf_counter_ns()
            out = fn(*args, **kwargs)
            parts.setdefault(name, []).append(time.perf_counter_ns() - t)
            return out
        return call

    kernels = engine_module.onestep_kernel, engine_module.decide_kernel
    engine_module.onestep_kernel = timed("  one-step kernel", kernels[0])
    engine_module.decide_kernel = timed("  layer kernel", kernels[1])
    env.engine.step = timed(" FilterEngine.step", env.engine.step)  # type: ignore[method-assign]
    env.filter = timed("SafetyFilter.filter", env.filter)  # type: ignore[method-assign]
    env.env.step = timed("inner env step", env.env.step)  # type: ignore[method-assign]
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 2)).astype(np.float32)
    whole: dict[str, list[int]] = {"filtered step": [], "bare step": []}
    try:
        for e in (env, bare):
            e.reset(seed=0)
        for a in actions:
            for name, e in (("filtered step", env), ("bare step", bare)):
                t = time.perf_counter_ns()
                _, _, terminated, truncated, _ = e.step(a)
                whole[name].append(time.perf_counter_ns() - t)
                if terminated or truncated:
                    e.reset()
    finally:
        engine_module.onestep_kernel, engine_module.decide_kernel = kernels
    skip = steps // 10  # warm-up
    print(f"a level-2 step, {steps} random proposals, medians [us]:")
    for name, vals in {**whole, **parts}.items():
        print(f"  {name:52s} {np.median(np.array(vals[skip:])) / 1e3:6.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--rounds", type=int, default=40)
    parser.add_argument("--calls", type=int, default=500)
    args = parser.parse_args()
    split(args.steps)
    o, d = _captured()
    dead = list(d)
    dead[5] = np.zeros_like(d[5])  # live: no world to decide
    one, many = [np.zeros(3)], [np.zeros(3) for _ in range(42)]
    calls = {
        f"one-step kernel ({len(o)} arguments)": (engine_module.onestep_kernel, o),
        f"layer kernel ({len(d)} arguments), one live world": (engine_module.decide_kernel, d),
        "layer kernel, the world not live": (engine_module.decide_kernel, dead),
        "trivial kernel, 1 array": (_trivial, one),
        "trivial kernel, 42 arrays": (_trivial, many),
    }
    for fn, a in calls.values():  # compile and warm up
        for _ in range(args.calls):
            fn(*a)
    times: dict[str, list[float]] = {k: [] for k in calls}
    for _ in range(args.rounds):
        for name, (fn, a) in calls.items():
            ts = np.empty(args.calls)
            for i in range(args.calls):
                t = time.perf_counter_ns()
                fn(*a)
                ts[i] = time.perf_counter_ns() - t
            times[name].append(float(np.median(ts)) / 1e3)
    print(f"kernel calls, level 2, one world, {args.rounds} rounds x {args.calls} calls, medians [us]:")
    for name, vals in times.items():
        print(f"  {name:52s} {np.median(vals):6.2f}")


if __name__ == "__main__":
    main()
