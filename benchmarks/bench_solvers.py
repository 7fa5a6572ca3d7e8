"""Solver benchmark of the CLF-CBF-QP: our back ends against IPOPT, OSQP-from-scratch and cvxpy.

Reported, never asserted. Two parts:

1. **Replay.** The paper's dynamic and static scenarios are simulated once with the default controller;
   then, for every logged step, the exact QP is rebuilt (logged state, u_ref = previous logged control,
   obstacles at their logged positions with their velocities) and copied. Every solver path runs over the
   same QP list; the list is replayed ``--repeats`` times, solvers interleaved per repeat.
2. **Scaling.** Our two back ends on random QPs with 2, 10, 50 and 200 obstacles in two layouts, "far"
   (obstacles 2–50 m away: rows inactive or dropped as redundant) and "crowded" (a ring of obstacles
   2 cm–1 m from the robot disc, static or moving away, so several rows are active but staying still
   stays feasible), with 256 barrier rows reserved.

Timing: ``time.perf_counter_ns`` around each solve call, garbage collector off while timing. Per QP the
median over the repeats is taken; the table reports the median, mean and 99th percentile of those
per-QP medians. Errors are ``max |u − u*|`` (∞-norm over v and ω, maximum over all QPs and repeats of
the successful solves) against cbf-gym's exact :class:`~cbf_gym.solvers.backends.ReferenceSolver`, or, where that
enumeration is too slow (≥ 50 obstacles), against a certified exact solution (see
:func:`benchmarks.baselines.certified_exact`). A failure is a QP on which the path reported anything but
"solved" in at least one repeat.

Usage::

    .venv/bin/python benchmarks/bench_solvers.py [--repeats N] [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import os
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: make the repository root importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
from numpy.typing import NDArray

from benchmarks.baselines import (
    Adapter,
    CvxpyParametric,
    DaqpRaw,
    IpoptBuiltOnce,
    IpoptRebuilt,
    OSQPFresh,
    Ours,
    certified_exact,
    reference_exact,
)
from benchmarks.qp_lists import LAYOUTS, Step, build_problems, replay_steps, scaling_steps
from benchmarks.report import clean, machine_info, render_markdown
from cbf_gym.control.controllers import CLFCBFQP
from cbf_gym.core.qp import QPProblem
from cbf_gym.params import Params, SolverParams
from cbf_gym.solvers.backends import DAQPSolver, OSQPSolver
from cbf_gym.world.scenarios import paper_dynamic, paper_static

__all__ = ["main", "render_markdown", "run", "run_replay", "run_scaling"]

RESULTS_DIR = Path(__file__).resolve().parent / "results"
SCALING_N = (2, 10, 50, 200)
SCALING_MAX_BARRIERS = 256
EXACT_TOL = 1e-5  # |u − u*| above this counts as wrong
REFERENCE_MAX_N = 10  # plain enumeration up to this many obstacles, certified solve above
PAPER_MS = {"static": 6.9, "dynamic": 6.6}  # IPOPT, mean per step, i9-13900HX (the paper)
OURS = "ours_daqp"


# ---------------------------------------------------------------------------------------------------------
# Timing
# ---------------------------------------------------------------------------------------------------------


def _stats_us(per_qp_ns: NDArray[np.float64]) -> dict[str, float]:
    us = per_qp_ns / 1e3
    return {"median_us": float(np.median(us)), "mean_us": float(np.mean(us)),
            "p99_us": float(np.percentile(us, 99))}


@contextlib.contextmanager
def _quiet_c_output(active: bool) -> Iterator[None]:
    """Point file descriptors 1 and 2 at /dev/null while ``active``.

    OSQP's C code prints "Polishing not needed ..." to stdout even with ``verbose=False`` when cvxpy
    turns polishing on; Python-level output is flushed first and restored afterwards.
    """
    if not active:
        yield
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


def time_adapters(
    adapters: Sequence[Adapter],
    problems: Sequence[QPProblem],
    exact: Sequence[NDArray[np.float64] | None],
    repeats: int,
) -> dict[str, dict[str, Any]]:
    """Replay ``problems`` through every adapter ``repeats`` times (adapters interleaved per repeat).

    Before each timed pass the adapter solves the list's last QP untimed: the first time this does the
    one-off work (casadi's build, OSQP's setup, cvxpy's compilation), later it warms the caches after the
    garbage collection, and a warm-started solver still starts the pass from the last QP's solution.

    Returns:
        Per adapter: timing statistics of the per-QP medians, failures (QPs not solved in some repeat)
        with their statuses, QPs off by more than :data:`EXACT_TOL`, the largest error, and for our
        back ends the median and largest iteration count.
    """
    n = len(problems)
    tokens = {a.key: [a.prepare(p) for p in problems] for a in adapters}
    times = {a.key: np.zeros((repeats, n)) for a in adapters}
    failed = {a.key: np.zeros(n, dtype=bool) for a in adapters}
    kinds: dict[str, Counter[str]] = {a.key: Counter() for a in adapters}
    err = {a.key: np.full(n, -np.inf) for a in adapters}
    clock = time.perf_counter_ns
    for rep in range(repeats):
        for a in adapters:
            toks, t_row = tokens[a.key], times[a.key][rep]
            results: list[tuple[NDArray[np.float64] | None, str]] = []
            gc.collect()
            with _quiet_c_output(getattr(a, "noisy_c_output", False)):
                a.solve(toks[-1])
                if isinstance(a, Ours):
                    a.iterations.clear()
                gc.disable()
                try:
                    for i in range(n):
                        t0 = clock()
                        results.append(a.solve(toks[i]))
                        t_row[i] = clock() - t0
                finally:
                    gc.enable()
            for i, (u, status) in enumerate(results):
                if status != "solved" or u is None or not np.all(np.isfinite(u)):
                    failed[a.key][i] = True
                    kinds[a.key][status if status != "solved" else "non-finite u"] += 1
                elif exact[i] is not None:
                    err[a.key][i] = max(err[a.key][i], float(np.max(np.abs(u - exact[i]))))
    out: dict[str, dict[str, Any]] = {}
    for a in adapters:
        e = err[a.key]
        good = np.isfinite(e)
        out[a.key] = {
            "label": a.label,
            **_stats_us(np.median(times[a.key], axis=0)),
            "failures": int(failed[a.key].sum()),
            "failure_statuses": dict(kinds[a.key]),
            "wrong": int((e > EXACT_TOL).sum()),
            "max_err": float(e[good].max()) if good.any() else None,
            "n_qps": n,
        }
        if isinstance(a, Ours) and a.iterations:
            out[a.key]["iter_median"] = float(np.median(a.iterations))
            out[a.key]["iter_max"] = int(max(a.iterations))
    return out


def _time_calls(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls [ns]."""
    clock = time.perf_counter_ns
    t = np.empty(repeats)
    for r in range(repeats):
        t0 = clock()
        fn()
        t[r] = clock() - t0
    return float(np.median(t))


def time_assembly(ctrl: CLFCBFQP, steps: Sequence[Step], repeats: int) -> dict[str, float]:
    """Per-step numpy work: barrier terms + CLF, ``QPAssembler.assemble``, and the whole ``ctrl.solve``.

    Returns medians over steps (of per-step medians over ``repeats``) [µs].
    """
    p = ctrl.params
    c = p.controller
    u_hi = p.robot.u_max
    u_lo = -u_hi
    terms_t, asm_t, full_t = [], [], []
    gc.collect()
    gc.disable()
    try:
        for s in steps:
            def terms(s: Step = s) -> tuple[object, object]:
                return ctrl.barriers(s.state, s.positions, s.velocities, s.radii), ctrl.clf_terms(
                    s.state, s.goal)

            bar, clf = terms()
            terms_t.append(_time_calls(terms, repeats))
            asm_t.append(_time_calls(
                lambda s=s, bar=bar, clf=clf: ctrl.assembler.assemble(
                    s.u_ref, clf, bar, c.alpha, u_lo, u_hi, gamma=c.gamma), repeats))
            full_t.append(_time_calls(
                lambda s=s: ctrl.solve(s.state, s.goal, s.positions, s.velocities, s.radii, s.u_ref),
                repeats))
    finally:
        gc.enable()
    return {"terms_us": float(np.median(terms_t)) / 1e3, "assemble_us": float(np.median(asm_t)) / 1e3,
            "controller_step_us": float(np.median(full_t)) / 1e3}


# ---------------------------------------------------------------------------------------------------------
# The two parts
# ---------------------------------------------------------------------------------------------------------


def _subsample(items: Sequence[Any], max_items: int | None) -> list[Any]:
    if max_items is None or len(items) <= max_items:
        return list(items)
    idx = np.unique(np.linspace(0, len(items) - 1, max_items).round().astype(int))
    return [items[i] for i in idx]


def _osqp_label(sp: SolverParams) -> str:
    return (f"ours: OSQP set up once, update + warm start (eps {sp.eps_abs:g}, "
            f"polishing {'on' if sp.polishing else 'off'})")


def replay_adapters(params: Params) -> list[Adapter]:
    """Every solver path of the replay, ours (daqp, the default) first."""
    return [
        Ours(DAQPSolver(params.solver.replace(backend="daqp")), OURS, "ours: daqp (default)"),
        Ours(OSQPSolver(params.solver.replace(backend="osqp")), "ours_osqp", _osqp_label(params.solver)),
        DaqpRaw(),
        OSQPFresh(),
        IpoptBuiltOnce(),
        IpoptRebuilt(),
        CvxpyParametric(),
    ]


def run_replay(name: str, repeats: int, max_qps: int | None = None) -> dict[str, Any]:
    """Part 1 for the paper's ``"dynamic"`` or ``"static"`` scenario.

    Args:
        name: Scenario name.
        repeats: Replays of the QP list.
        max_qps: Use only this many QPs (evenly spaced over the run), for smoke runs.

    Returns:
        Scenario facts, per-solver results (keyed as in :func:`replay_adapters`) and assembly times.
    """
    params = Params()
    scenario = paper_dynamic() if name == "dynamic" else paper_static()
    steps, logged_u = replay_steps(scenario, params)
    ctrl = CLFCBFQP(params, solver=DAQPSolver(params.solver))
    problems = build_problems(ctrl, steps)
    # The rebuilt QPs must be the ones the simulation solved: daqp on them reproduces the logged controls.
    replay_dev = max(float(np.max(np.abs(ctrl.solver.solve(p).u - u)))
                     for p, u in zip(problems, logged_u, strict=True))
    idx = _subsample(range(len(problems)), max_qps)
    problems = [problems[i] for i in idx]
    steps = [steps[i] for i in idx]
    exact = [reference_exact(p) for p in problems]
    adapters = replay_adapters(params)
    solvers = time_adapters(adapters, problems, exact, repeats)
    cvx = next(a for a in adapters if isinstance(a, CvxpyParametric))
    solvers["cvxpy"]["label"] = f"cvxpy (Parameters, built once) → {cvx.solver_name}"
    assembly = time_assembly(CLFCBFQP(params, solver=DAQPSolver(params.solver)), steps, max(repeats, 5))
    base = solvers[OURS]["median_us"]
    for r in solvers.values():
        r["ratio"] = r["median_us"] / base
    return {
        "scenario": name,
        "n_steps": len(logged_u),
        "n_qps": len(problems),
        "n_obstacles": len(scenario.obstacles),
        "max_barriers": params.solver.max_barriers,
        "replay_vs_log_max_dev": replay_dev,
        "exact_unavailable": sum(e is None for e in exact),
        "paper_ipopt_ms": PAPER_MS[name],
        "solvers": solvers,
        "assembly": assembly,
    }


def run_scaling(
    ns: Sequence[int] = SCALING_N, k: int = 100, repeats: int = 5, seed: int = 0
) -> list[dict[str, Any]]:
    """Part 2: our daqp and OSQP paths against the obstacle count, in both layouts.

    Args:
        ns: Obstacle counts.
        k: Random QPs per (layout, count).
        repeats: Repeats of each QP list.
        seed: Seed of the instance generator; cell (layout, n) draws from
            ``np.random.default_rng([seed, LAYOUTS.index(layout), n])``.

    Returns:
        One dict per (layout, count).
    """
    params = Params(solver=SolverParams(max_barriers=SCALING_MAX_BARRIERS))
    rows: list[dict[str, Any]] = []
    for li, layout in enumerate(LAYOUTS):
        for n in ns:
            ctrl = CLFCBFQP(params, solver=DAQPSolver(params.solver))
            steps = scaling_steps(layout, n, k, np.random.default_rng([seed, li, n]), params)
            problems = build_problems(ctrl, steps)
            if n <= REFERENCE_MAX_N:
                exact, how = [reference_exact(p) for p in problems], "reference"
            else:
                cert = [certified_exact(p) for p in problems]
                exact = [u for u, _ in cert]
                bad = [why for _, why in cert if why != "certified"]
                how = "certified" + (f" ({len(bad)} not: {bad[0]})" if bad else "")
            adapters: list[Adapter] = [
                Ours(DAQPSolver(params.solver.replace(backend="daqp")), "daqp", "daqp"),
                Ours(OSQPSolver(params.solver.replace(backend="osqp")), "osqp", "osqp"),
            ]
            res = time_adapters(adapters, problems, exact, repeats)
            bar = params.solver.max_barriers
            in_use = [int(np.isfinite(p.l[1:1 + bar][:p.n_barriers]).sum()) for p in problems]
            active = []
            for p, u in zip(problems, exact, strict=True):
                if u is None:
                    continue
                lb = p.l[1:1 + p.n_barriers]
                slack = p.A[1:1 + p.n_barriers, :2] @ u - lb
                active.append(int((np.isfinite(lb) & (slack <= 1e-7)).sum()))
            asm = time_assembly(ctrl, steps[: min(len(steps), 20)], 3)
            rows.append({
                "layout": layout, "n_obstacles": n, "n_qps": len(problems), "max_barriers": SCALING_MAX_BARRIERS,
                "rows_in_use_mean": float(np.mean(in_use)),
                "active_mean": float(np.mean(active)) if active else None,
                "active_max": int(max(active)) if active else None,
                "assembly_us": asm["terms_us"] + asm["assemble_us"],
                "exact_by": how, "exact_unavailable": sum(e is None for e in exact),
                "daqp": res["daqp"], "osqp": res["osqp"],
            })
    return rows


def run(repeats: int = 5, quick: bool = False, out_dir: Path | None = RESULTS_DIR,
        command: str = "python benchmarks/bench_solvers.py") -> dict[str, Any]:
    """Run both parts, write ``solvers.md`` and ``solvers.json`` into ``out_dir`` (unless ``None``).

    Args:
        repeats: Repeats of every QP list.
        quick: Smoke run: 3 QPs per scenario, 2 per scaling cell, one repeat.
        out_dir: Where to write the results.
        command: The command line recorded in the report.

    Returns:
        Everything reported, as plain data.
    """
    t0 = time.perf_counter()
    machine = machine_info()
    if quick:
        repeats = 1
    max_qps = 3 if quick else None
    replay = [run_replay(name, repeats, max_qps) for name in ("dynamic", "static")]
    scaling = run_scaling(k=2 if quick else 100, repeats=repeats)
    result: dict[str, Any] = {
        "command": command, "repeats": repeats, "quick": quick, "baseline": OURS, "machine": machine,
        "replay": replay, "scaling": scaling,
    }
    result["wall_s"] = time.perf_counter() - t0
    result = clean(result)
    result["markdown"] = render_markdown(result)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "solvers.md").write_text(result["markdown"])
        (out_dir / "solvers.json").write_text(
            json.dumps({k: v for k, v in result.items() if k != "markdown"}, indent=2, allow_nan=False))
    return result


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="replays of every QP list (default 5)")
    ap.add_argument("--quick", action="store_true", help="smoke run: a few QPs, one repeat")
    ap.add_argument("--out", type=Path, default=RESULTS_DIR, help="output folder (default benchmarks/results)")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    cmd = "python benchmarks/bench_solvers.py" + (f" --repeats {args.repeats}" if args.repeats != 5 else "") + (
        " --quick" if args.quick else "")
    result = run(args.repeats, args.quick, args.out, cmd)
    print(result["markdown"], end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
