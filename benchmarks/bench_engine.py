"""The filter engine against a baseline tree, side by side: single env, native vector env, memory, first step.

Every measurement runs in a fresh worker process (``--worker``) on one tree (``PYTHONPATH``), and the rounds
interleave the trees and the configurations, so that load bursts of other jobs hit both alike; a first round warms
the numba caches and is not counted. Per configuration: the median over rounds of each round's median.

* ``single``: one env, ``gym.make`` (level 1 and 2): bare step, ``SafetyFilter(horizon=0)`` and the default filter
  (horizon layer): median and p99 of one ``step`` [µs], uniform random proposals.
* ``vector``: ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` with N worlds (random-scene resets):
  bare, ``VectorSafetyFilter(horizon=0)`` and the default: robot-steps/s.
* ``memory``: resident set size after 200 default-filter steps at N = 1024 [MB].
* ``first``: the first filtered step of a fresh interpreter (import excluded) with a cold numba cache (a fresh
  ``NUMBA_CACHE_DIR``) and with the warm one [s].

Usage::

    python benchmarks/bench_engine.py [--baseline DIR] [--rounds 3] [--sizes 256] [--out benchmarks/results]

``--baseline`` is a checkout of the commit to compare with (default: a git worktree of ``8b1ad4a``, main before the
engine, made in a temporary folder). Reported, never asserted. Compare rows of one run only.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BASE_COMMIT = "8b1ad4a"
SINGLE = [(lvl, mode) for lvl in (1, 2) for mode in ("bare", "one-step", "default")]


def _worker(cfg: dict[str, Any]) -> dict[str, Any]:
    """Run one measurement in this process (the tree is whatever ``cbf_gym`` imports)."""
    import gymnasium as gym
    import numpy as np

    import cbf_gym

    rng = np.random.default_rng(0)
    kind = cfg["kind"]
    if kind == "first":  # construction, reset and the first filtered step (the imports excluded)
        t = time.perf_counter()
        env = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=2))
        env.reset(seed=0)
        env.step(np.array([1.0, 0.0], dtype=np.float32))
        return {"seconds": time.perf_counter() - t}
    if kind == "single":
        base = gym.make("cbf_gym/UnicycleNav-v0", level=cfg["level"])
        env = base if cfg["mode"] == "bare" else cbf_gym.SafetyFilter(
            base, **({"horizon": 0} if cfg["mode"] == "one-step" else {}))
        env.reset(seed=0)
        times = []
        for i in range(cfg["steps"] + 100):
            a = rng.uniform(-1, 1, 2).astype(np.float32)
            t = time.perf_counter()
            _, _, term, trunc, _ = env.step(a)
            if i >= 100:
                times.append(time.perf_counter() - t)
            if term or trunc:
                env.reset()
        return {"median_us": float(np.median(times)) * 1e6, "p99_us": float(np.percentile(times, 99)) * 1e6}
    n = cfg["n"]
    envs = gym.make_vec("cbf_gym/UnicycleNav-v0", n, vectorization_mode="vector_entry_point", level=cfg["level"])
    if cfg["mode"] != "bare":
        envs = cbf_gym.VectorSafetyFilter(envs, **({"horizon": 0} if cfg["mode"] == "one-step" else {}))
    envs.reset(seed=0)
    times = []
    for i in range(cfg["steps"] + 10):
        a = rng.uniform(-1, 1, (n, 2))
        t = time.perf_counter()
        envs.step(a)
        if i >= 10:
            times.append(time.perf_counter() - t)
    out = {"robot_steps_per_s": n / float(np.median(times))}
    if kind == "memory":
        out["rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def _run(tree: Path, cfg: dict[str, Any], env: dict[str, str] | None = None) -> dict[str, Any]:
    penv = dict(os.environ, PYTHONPATH=str(tree), **(env or {}))
    out = subprocess.run([sys.executable, __file__, "--worker", json.dumps(cfg)], env=penv, check=True,
                         capture_output=True, text=True, cwd=tempfile.gettempdir())
    return json.loads(out.stdout.strip().splitlines()[-1])


def _baseline(path: Path | None) -> Path:
    if path is not None:
        return path
    target = Path(tempfile.mkdtemp(prefix="cbf_gym_base_")) / "tree"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(target), BASE_COMMIT], check=True,
                   capture_output=True)
    return target


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--baseline", type=Path, default=None)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--sizes", type=int, nargs="+", default=[256])
    parser.add_argument("--single-steps", type=int, default=1500)
    parser.add_argument("--vector-steps", type=int, default=60)
    parser.add_argument("--skip-first", action="store_true", help="skip the cold-cache first-step measurement")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args()
    if args.worker is not None:
        print(json.dumps(_worker(json.loads(args.worker))))
        return
    trees = {"baseline": _baseline(args.baseline), "engine": ROOT}
    cfgs = [{"kind": "single", "level": lvl, "mode": mode, "steps": args.single_steps} for lvl, mode in SINGLE]
    cfgs += [{"kind": "vector", "level": lvl, "mode": mode, "n": n, "steps": args.vector_steps}
             for n in args.sizes for lvl in (1, 2) for mode in ("bare", "one-step", "default")]
    cfgs.append({"kind": "memory", "level": 2, "mode": "default", "n": 1024, "steps": 200})
    results: dict[str, dict[str, list[dict[str, Any]]]] = {t: {} for t in trees}
    for r in range(args.rounds + 1):
        for cfg in cfgs:
            for name, tree in trees.items():
                res = _run(tree, cfg)
                if r:  # round 0 warms the caches
                    results[name].setdefault(json.dumps(cfg, sort_keys=True), []).append(res)
        print(f"round {r} done", file=sys.stderr)
    first: dict[str, dict[str, float]] = {}
    if not args.skip_first:
        for name, tree in trees.items():
            cold = tempfile.mkdtemp(prefix="numba_cold_")
            first[name] = {"cold_s": _run(tree, {"kind": "first"}, {"NUMBA_CACHE_DIR": cold})["seconds"],
                           "warm_s": _run(tree, {"kind": "first"}, {"NUMBA_CACHE_DIR": cold})["seconds"]}
    lines = [f"# bench_engine ({time.strftime('%Y-%m-%d %H:%M')}, {platform.processor() or platform.machine()}, "
             f"{os.cpu_count()} cores, {args.rounds} rounds; baseline {trees['baseline']})", "",
             "| configuration | baseline | engine | engine / baseline |", "|---|---|---|---|"]
    import numpy as np

    for key in results["engine"]:
        cfg = json.loads(key)
        label = " ".join(f"{k}={v}" for k, v in cfg.items() if k not in ("steps", "kind"))
        for metric in results["engine"][key][0]:
            vals = {t: float(np.median([x[metric] for x in results[t][key]])) for t in trees}
            lines.append(f"| {cfg['kind']} {label} {metric} | {vals['baseline']:.4g} | {vals['engine']:.4g} | "
                         f"{vals['engine'] / vals['baseline']:.3g} |")
    for name, f in first.items():
        lines.append(f"| first filtered step, {name} | cold {f['cold_s']:.2f} s | warm {f['warm_s']:.2f} s | |")
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_engine.md").write_text(text)
    (args.out / "bench_engine.json").write_text(json.dumps({"results": results, "first": first}, indent=1))


if __name__ == "__main__":
    main()
