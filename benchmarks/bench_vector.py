"""Vector throughput: the native UnicycleNavVectorEnv against CartPoleVectorEnv and SyncVectorEnv (issue 11).

Robot-steps/s (worlds × steps per second, one process, pre-sampled random actions in [-1, 1]) for
N ∈ {1, 16, 64, 256, 1024}, all in one run, the rows interleaved per round so machine noise hits them alike;
the tables show medians over the rounds and each row's ratio to Gymnasium's ``CartPoleVectorEnv`` at the
same N of the same round. Rows:

* ``native, UnicycleNav-v0`` — ``gym.make_vec("cbf_gym/UnicycleNav-v0", N, "vector_entry_point")``
  (level 1, five crossing obstacles, walls), random actions: episodes end by collisions and the time limit,
  so the autoresets (each drawing a random scene with the single env's scene code) are included.
* ``native, step path`` — the same env with ``terminate_on_collision=False`` and no time limit: the batched
  step alone (dynamics, obstacle events, sweep, observation), no resets.
* ``native, PaperStatic-v0`` — the paper's fixed scene (its reset state is copied, not redrawn).
* ``CartPoleVectorEnv`` — ``gym.make_vec("CartPole-v1", N, "vector_entry_point")``.
* ``SyncVectorEnv of UnicycleNav-v0`` — ``gym.make_vec(..., vectorization_mode="sync")`` (N ≤ 64).
* ``one-step filter`` / ``horizon layer`` — hooks: ``cbf_gym.VectorSafetyFilter(env, horizon=0)`` and with
  its default horizon, on the native env, when that class exists (it does since issue 11 part 2).
* PPO steps/s (SB3 ``MlpPolicy``, one torch thread, n_envs = 8) through ``cbf_gym.sb3.VecEnvAdapter``, with
  and without the one-step filter — a hook, run when SB3 and the adapter import.

Compile time: a fresh process with an empty numba cache (``NUMBA_CACHE_DIR`` a new folder) times the
import and the first reset + step of the native env (the kernels compile), then a second process on that
cache (they load).

Memory: resident set size of a fresh process after building the native env at N = 1024 (with and without
the one-step filter) and stepping it, and the increase over the same process after ``import cbf_gym``.

Usage:
    .venv/bin/python benchmarks/bench_vector.py [--seconds 0.15] [--repeats 9] [--quick] [--no-ppo]

Writes ``benchmarks/results/vector.md``, ``vector.json`` and ``vector.png`` (``--out DIR`` elsewhere).
Reported, never asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the repository root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym
import numpy as np

import cbf_gym
from benchmarks.report import machine_info

SIZES = (1, 16, 64, 256, 1024)
ID = "cbf_gym/UnicycleNav-v0"
OUT = Path(__file__).resolve().parent / "results"


def _native(n: int, **kwargs: Any) -> gym.vector.VectorEnv:
    return gym.make_vec(kwargs.pop("env_id", ID), num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def _filtered(n: int, horizon: float | None) -> gym.vector.VectorEnv | None:
    """Hook: the batched filter of issue 11 part 2 on the native env (None when it does not exist)."""
    vector_filter = getattr(cbf_gym, "VectorSafetyFilter", None)
    if vector_filter is None:
        return None
    return vector_filter(_native(n), horizon=horizon) if horizon is not None else vector_filter(_native(n))


# row name -> (sizes it runs at, factory(n) -> vector env or None, action kind)
ROWS: dict[str, tuple[tuple[int, ...], Callable[[int], Any], str]] = {
    "CartPoleVectorEnv": (SIZES, lambda n: gym.make_vec("CartPole-v1", num_envs=n,
                                                        vectorization_mode="vector_entry_point"), "discrete"),
    "native, UnicycleNav-v0": (SIZES, lambda n: _native(n), "box"),
    "native, step path (no resets)": (SIZES, lambda n: _native(n, terminate_on_collision=False,
                                                               max_episode_steps=10**9), "box"),
    "native, PaperStatic-v0": (SIZES, lambda n: _native(n, env_id="cbf_gym/PaperStatic-v0"), "box"),
    "SyncVectorEnv of UnicycleNav-v0": ((1, 16, 64), lambda n: gym.make_vec(ID, num_envs=n,
                                                                            vectorization_mode="sync"), "box"),
    "one-step filter (VectorSafetyFilter, horizon=0)": (SIZES, lambda n: _filtered(n, 0.0), "box"),
    "horizon layer (VectorSafetyFilter, default horizon)": ((1, 16, 64), lambda n: _filtered(n, None), "box"),
}


def _actions(kind: str, n: int, rng: np.random.Generator) -> list[Any]:
    if kind == "discrete":
        return [rng.integers(0, 2, n) for _ in range(32)]
    return [rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32) for _ in range(32)]


def _timed(env: Any, actions: list[Any], seconds: float, cursor: list[int]) -> float:
    """Robot-steps/s of ``env.step`` over at least ``seconds`` (cycling through ``actions``)."""
    n, steps, start = env.num_envs, 0, time.perf_counter()
    while True:
        env.step(actions[cursor[0] % len(actions)])
        cursor[0] += 1
        steps += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return n * steps / elapsed


def throughput(sizes: tuple[int, ...], seconds: float, repeats: int) -> dict[str, dict[int, list[float]]]:
    """Per row and N, robot-steps/s of every round.

    Within a round the rows run one after the other at each N, CartPoleVectorEnv first, so that a row's
    ratio to it compares runs a few tenths of a second apart; the rounds spread load bursts of other jobs.
    """
    rng = np.random.default_rng(0)
    cases: dict[int, list[tuple[str, Any, list[Any], list[int]]]] = {}
    skipped = set()
    for name, (row_sizes, factory, kind) in ROWS.items():
        for n in row_sizes:
            if n not in sizes or name in skipped:
                continue
            env = factory(n)
            if env is None:
                print(f"skipped {name}: not available")
                skipped.add(name)
                continue
            env.reset(seed=0)
            actions, cursor = _actions(kind, n, rng), [0]
            _timed(env, actions, 0.05, cursor)  # warm-up
            cases.setdefault(n, []).append((name, env, actions, cursor))
    results: dict[str, dict[int, list[float]]] = {}
    for r in range(repeats):
        for n, row in cases.items():
            for name, env, actions, cursor in row:
                results.setdefault(name, {}).setdefault(n, []).append(_timed(env, actions, seconds, cursor))
        print(f"round {r + 1}/{repeats} done", flush=True)
    return results


_MEMORY_SCRIPT = """
import sys
import numpy as np
def rss(key="VmRSS"):  # /proc, not getrusage: ru_maxrss survives exec and counts the forking parent
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) / 1024
import gymnasium as gym, cbf_gym
base = rss()
env = gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=1024, vectorization_mode="vector_entry_point")
if sys.argv[1] == "filter":
    env = cbf_gym.VectorSafetyFilter(env, horizon=0)
env.reset(seed=0)
rng = np.random.default_rng(0)
for _ in range(200):
    env.step(rng.uniform(-1, 1, (1024, 2)).astype(np.float32))
print(base, rss(), rss("VmHWM"))
"""


_COMPILE_SCRIPT = """
import time
start = time.perf_counter()
import gymnasium as gym, numpy as np, cbf_gym
from cbf_gym.envs import step_kernels  # numba and the kernels' module (they compile or load on first call)
imported = time.perf_counter()
env = gym.make_vec("cbf_gym/UnicycleNav-v0", num_envs=4, vectorization_mode="vector_entry_point")
env.reset(seed=0)
env.step(np.zeros((4, 2), dtype=np.float32))
print(imported - start, time.perf_counter() - imported)
"""


def compile_times() -> dict[str, dict[str, float]]:
    """Import and first reset + step [s] of the native env, with an empty numba cache and then with it filled."""
    import tempfile

    out = {}
    with tempfile.TemporaryDirectory() as cache:
        for kind in ("cold cache", "warm cache"):
            proc = subprocess.run([sys.executable, "-c", _COMPILE_SCRIPT], capture_output=True, text=True, check=True,
                                  cwd=Path(__file__).resolve().parents[1], env={**os.environ, "NUMBA_CACHE_DIR": cache})
            imported, first = (float(x) for x in proc.stdout.split())
            out[kind] = {"import_s": imported, "first_reset_and_step_s": first}
    return out


def memory() -> dict[str, dict[str, float]]:
    """RSS [MB] at N = 1024 in a fresh process: after ``import cbf_gym``, after 200 steps, peak."""
    out = {}
    kinds = ["bare"] + (["filter"] if hasattr(cbf_gym, "VectorSafetyFilter") else [])
    for kind in kinds:
        proc = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, kind], capture_output=True, text=True,
                              check=True, cwd=Path(__file__).resolve().parents[1])
        base, now, peak = (float(x) for x in proc.stdout.split())
        out[kind] = {"rss_after_import_mb": base, "rss_mb": now, "peak_rss_mb": peak, "increase_mb": now - base}
    return out


def ppo(total: int) -> dict[str, float] | None:
    """Hook: SB3 PPO (MlpPolicy, 1 torch thread, n_envs = 8) steps/s, bare and through the one-step filter."""
    try:
        import torch
        from stable_baselines3 import PPO

        from cbf_gym.sb3 import VecEnvAdapter
    except ImportError as exc:
        print(f"skipped PPO: {exc}")
        return None
    torch.set_num_threads(1)
    out = {}
    for name, horizon in (("bare", None), ("one-step filter", 0.0)):
        if horizon is not None and not hasattr(cbf_gym, "VectorSafetyFilter"):
            continue
        venv = _native(8) if horizon is None else _filtered(8, horizon)
        model = PPO("MlpPolicy", VecEnvAdapter(venv), n_steps=256, batch_size=256, n_epochs=4, seed=0,
                    device="cpu", verbose=0)
        model.learn(512)  # warm-up
        start = time.perf_counter()
        model.learn(total, reset_num_timesteps=False)
        out[name] = total / (time.perf_counter() - start)
    return out


def _fmt(x: float) -> str:
    return f"{x:,.0f}"


def render_markdown(data: dict[str, Any]) -> str:
    """The report: the throughput table (medians, ratio to CartPoleVectorEnv), memory, PPO, machine."""
    cart = data["rounds"].get("CartPoleVectorEnv", {})
    sizes = sorted({int(n) for rows in data["rounds"].values() for n in rows})
    lines = ["# Vector throughput (issue 11)", "",
             f"Robot-steps/s, median of {data['repeats']} rounds of ≥ {data['seconds']} s per row and N "
             f"(1-min load average at the start: {data['machine']['load_avg_1min']:.1f} on "
             f"{data['machine']['cpus_usable']} usable cores; other jobs shared the machine). "
             "In brackets: the median over rounds of the row's ratio to CartPoleVectorEnv at the same N in "
             "the same round.", "",
             "| row | " + " | ".join(f"N = {n}" for n in sizes) + " |",
             "|---|" + "---:|" * len(sizes)]
    for name, rows in data["rounds"].items():
        cells = []
        for n in sizes:
            if str(n) not in rows and n not in rows:
                cells.append("—")
                continue
            vals = rows.get(n, rows.get(str(n)))
            ref = cart.get(n, cart.get(str(n)))
            ratio = f" ({statistics.median(a / b for a, b in zip(vals, ref, strict=False)):.2f})" \
                if ref and name != "CartPoleVectorEnv" else ""
            cells.append(_fmt(statistics.median(vals)) + ratio)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "## Memory at N = 1024 (fresh process, after 200 steps)", "",
              "| env | RSS after `import cbf_gym` [MB] | RSS [MB] | peak RSS [MB] | increase [MB] |",
              "|---|---:|---:|---:|---:|"]
    for kind, m in data["memory"].items():
        lines.append(f"| {kind} | {m['rss_after_import_mb']:.0f} | {m['rss_mb']:.0f} | {m['peak_rss_mb']:.0f} | "
                     f"{m['increase_mb']:.0f} |")
    if data.get("compile"):
        lines += ["", "## Compiled kernels: import and first call (fresh processes)", "",
                  "| numba cache | import [s] | first reset + step [s] |", "|---|---:|---:|"]
        lines += [f"| {k} | {v['import_s']:.2f} | {v['first_reset_and_step_s']:.2f} |"
                  for k, v in data["compile"].items()]
    if data.get("ppo"):
        lines += ["", "## PPO (SB3 MlpPolicy, 1 torch thread, n_envs = 8, n_steps = 256, 4 epochs)", "",
                  "| env | steps/s |", "|---|---:|"]
        lines += [f"| {k} | {_fmt(v)} |" for k, v in data["ppo"].items()]
    m = data["machine"]
    lines += ["", f"Machine: {m['cpu']}, Python {m['python']}, numpy {m['versions']['numpy']}, "
              f"gymnasium {data['gymnasium']}."]
    return "\n".join(lines) + "\n"


def plot(data: dict[str, Any], path: Path) -> None:
    """Log-log plot of robot-steps/s against N, one line per row."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for name, rows in data["rounds"].items():
        ns = sorted(int(n) for n in rows)
        ax.plot(ns, [statistics.median(rows.get(n, rows.get(str(n)))) for n in ns], marker="o", label=name)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("number of worlds N")
    ax.set_ylabel("robot-steps/s")
    ax.set_title("Vector throughput (one process)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    """Run everything and write the report."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.15, help="minimum time per row, N and round [s]")
    parser.add_argument("--repeats", type=int, default=9, help="rounds (the table shows medians)")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    parser.add_argument("--ppo-steps", type=int, default=4096)
    parser.add_argument("--no-ppo", action="store_true")
    parser.add_argument("--quick", action="store_true", help="smoke run: N ∈ {1, 16}, one short round, no PPO")
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args()
    if args.quick:
        args.sizes, args.seconds, args.repeats, args.no_ppo = [1, 16], 0.02, 1, True
    machine = machine_info()
    rounds = throughput(tuple(args.sizes), args.seconds, args.repeats)
    data = {"seconds": args.seconds, "repeats": args.repeats, "machine": machine, "gymnasium": gym.__version__,
            "rounds": {name: {str(n): v for n, v in rows.items()} for name, rows in rounds.items()},
            "memory": memory() if not args.quick else {},
            "compile": compile_times(),
            "ppo": None if args.no_ppo else ppo(args.ppo_steps)}
    report = render_markdown(data)
    print(report)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "vector.md").write_text(report)
    (args.out / "vector.json").write_text(json.dumps(data, indent=1))
    plot(data, args.out / "vector.png")
    print(f"wrote {args.out / 'vector.md'}, vector.json, vector.png", file=sys.stderr)


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    main()
