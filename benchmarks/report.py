"""Report of :mod:`benchmarks.bench_solvers`: machine facts, the markdown tables, strict JSON data."""

from __future__ import annotations

import math
import os
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["clean", "machine_info", "render_markdown"]


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "not installed"


def machine_info() -> dict[str, Any]:
    """Platform, CPU and library versions."""
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "platform": platform.platform(), "cpu": cpu, "cpu_count": os.cpu_count(), "cpus_usable": affinity,
        "python": platform.python_version(),
        "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "versions": {d: _version(d) for d in ("numpy", "scipy", "osqp", "daqp", "casadi", "cvxpy", "clarabel")},
    }


def _f(x: float | None, nd: int = 1) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    return f"{x:,.{nd}f}"


def _e(x: float | None) -> str:
    return "—" if x is None else f"{x:.1e}"


def _fails(r: dict[str, Any]) -> str:
    """Failed QPs, with the statuses seen (counted over all repeats)."""
    if not r["failures"]:
        return "0"
    kinds = ", ".join(f"{k} ×{c}" for k, c in sorted(r["failure_statuses"].items()))
    return f"{r['failures']} ({kinds})"


def _err(r: dict[str, Any]) -> str:
    return _e(r["max_err"]) + (f" ({r['wrong']} > 1e-5)" if r["wrong"] else "")


def render_markdown(result: dict[str, Any]) -> str:
    """The report as markdown (the same text is printed and written to ``solvers.md``)."""
    m = result["machine"]
    v = m["versions"]
    lines = [
        "# cbf-gym solver benchmark",
        "",
        f"Command: `{result['command']}`  ",
        f"Machine: {m['platform']}, {m['cpu']}, {m['cpu_count']} CPUs ({m['cpus_usable']} usable), "
        f"Python {m['python']}, 1-min load average before the run {_f(m['load_avg_1min'], 2)}  ",
        "Versions: " + ", ".join(f"{k} {val}" for k, val in v.items()) + "  ",
        f"Repeats: {result['repeats']}{' (quick smoke run)' if result['quick'] else ''}. Times are per solve "
        "call: median / mean / p99 over the QPs of each QP's median over the repeats.",
        "",
    ]
    for rep in result["replay"]:
        a = rep["assembly"]
        lines += [
            f"## Replay: paper's {rep['scenario']} scenario ({rep['n_qps']} QPs of {rep['n_steps']} steps, "
            f"{rep['n_obstacles']} obstacles, {rep['max_barriers']} barrier rows reserved)",
            "",
            "| solver path | median µs | mean µs | p99 µs | × ours (median) | max abs(u − u*) | failures | "
            "> 1e-5 |",
            "|---|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in rep["solvers"].values():
            lines.append(
                f"| {r['label']} | {_f(r['median_us'])} | {_f(r['mean_us'])} | {_f(r['p99_us'])} | "
                f"{_f(r['ratio'], 2)} | {_e(r['max_err'])} | {_fails(r)} | {r['wrong']} |")
        paper_us = rep["paper_ipopt_ms"] * 1e3
        lines += [
            f"| IPOPT in the paper (i9-13900HX, mean per step) | — | {_f(paper_us)} | — | "
            f"{_f(paper_us / rep['solvers'][result['baseline']]['mean_us'], 0)} (mean / our mean) | — | — | — |",
            "",
            f"Where the time goes per step (median): barrier terms + CLF {_f(a['terms_us'])} µs, "
            f"`QPAssembler.assemble` {_f(a['assemble_us'])} µs, the whole `CLFCBFQP.solve` with daqp "
            f"{_f(a['controller_step_us'])} µs (our daqp call alone: "
            f"{_f(rep['solvers'][result['baseline']]['median_us'])} µs, raw `daqp.solve`: "
            f"{_f(rep['solvers']['daqp_raw']['median_us'])} µs). "
            f"Rebuilt QPs reproduce the simulation's logged controls to {_e(rep['replay_vs_log_max_dev'])}.",
            "",
        ]
    sc = result["scaling"]
    if sc:
        lines += [
            f"## Scaling: our back ends vs obstacle count ({sc[0]['n_qps']} random QPs per cell, "
            f"{sc[0]['max_barriers']} barrier rows reserved)",
            "",
            "QPs are independent random instances (no closed loop), so a warm start carries nothing useful. "
            "\"rows\": barrier rows kept after the box-redundancy test (mean); \"active\": active barrier "
            "rows at the exact optimum (mean / max); \"assembly\": barrier terms + CLF + assemble per QP "
            "(median); \"iters\": back-end iterations (median / max); \"fail\": QPs not solved in some "
            "repeat (statuses counted over all repeats). Max err = max abs(u − u*) against the exact solution: "
            "\"reference\" = ReferenceSolver (enumeration), \"certified\" = Clarabel at 1e-10, then "
            "ReferenceSolver on its near-active rows, accepted only if feasible for the full QP.",
            "",
            "| layout | N | rows | active | assembly µs | daqp median µs | daqp p99 µs | daqp fail | "
            "daqp max err | OSQP median µs | OSQP p99 µs | OSQP iters | OSQP fail | OSQP max err | exact by |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
        ]
        for r in sc:
            d, o = r["daqp"], r["osqp"]
            act = "—" if r["active_mean"] is None else f"{r['active_mean']:.2f} / {r['active_max']}"
            iters = f"{o['iter_median']:.0f} / {o['iter_max']}" if "iter_median" in o else "—"
            lines.append(
                f"| {r['layout']} | {r['n_obstacles']} | {_f(r['rows_in_use_mean'])} | {act} | "
                f"{_f(r['assembly_us'])} | {_f(d['median_us'])} | {_f(d['p99_us'])} | {_fails(d)} | "
                f"{_err(d)} | {_f(o['median_us'])} | {_f(o['p99_us'])} | {iters} | {_fails(o)} | "
                f"{_err(o)} | {r['exact_by']} |")
        lines.append("")
    lines.append(f"Total benchmark wall time: {result['wall_s']:.1f} s.")
    return "\n".join(lines) + "\n"


def clean(x: Any) -> Any:
    """NaN/inf → None so the JSON is strict."""
    if isinstance(x, dict):
        return {k: clean(val) for k, val in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean(val) for val in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
