"""Where a cold numba compile goes: self time per compiled function of the first filtered step.

Run it with an empty cache (``NUMBA_CACHE_DIR=$(mktemp -d) python benchmarks/compile_profile.py``): it builds
``SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=2))``, resets it and takes one step, listening to numba's
``numba:compile`` events; a function's *self* time is its compile less that of the functions compiled inside it.
With a warm cache nothing compiles and the list is empty. Reported, never asserted.

Usage::

    NUMBA_CACHE_DIR=$(mktemp -d) python benchmarks/compile_profile.py [--top 20]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np
from numba.core import event

import cbf_gym


class _Compiles(event.Listener):
    """Nested compile timer: (self seconds, total seconds, function) per compile."""

    def __init__(self) -> None:
        self.stack: list[list[Any]] = []
        self.done: list[tuple[float, float, str]] = []

    def on_start(self, ev: event.Event) -> None:
        fn = ev.data["dispatcher"].py_func
        self.stack.append([f"{fn.__module__}.{fn.__qualname__}", time.perf_counter(), 0.0])

    def on_end(self, ev: event.Event) -> None:
        name, start, inner = self.stack.pop()
        total = time.perf_counter() - start
        if self.stack:
            self.stack[-1][2] += total
        self.done.append((total - inner, total, name))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=20)
    args = parser.parse_args()
    listener = _Compiles()
    event.register("numba:compile", listener)
    t = time.perf_counter()
    env = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=2))
    env.reset(seed=0)
    env.step(np.array([1.0, 0.0], dtype=np.float32))
    print(f"first filtered step (construction, reset, step): {time.perf_counter() - t:.2f} s, "
          f"{len(listener.done)} compiles")
    per: dict[str, list[float]] = {}
    for own, _total, name in listener.done:
        per.setdefault(name, []).append(own)
    rows = sorted(per.items(), key=lambda kv: -sum(kv[1]))[: args.top]
    print(f"{'self [s]':>9} {'times':>5}  function")
    for name, owns in rows:
        print(f"{sum(owns):9.2f} {len(owns):5d}  {name}")


if __name__ == "__main__":
    main()
