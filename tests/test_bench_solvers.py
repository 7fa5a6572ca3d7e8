"""Smoke test of the solver benchmark: every row is produced with finite numbers (timings never asserted)."""

from __future__ import annotations

import importlib
import json
import math
import os
import sys
from pathlib import Path

import pytest

pytest.importorskip("casadi")
pytest.importorskip("cvxpy")
pytest.importorskip("clarabel")

ROOT = Path(__file__).resolve().parents[1]


if str(ROOT) not in sys.path:  # benchmarks/ is not part of the installed package
    sys.path.insert(0, str(ROOT))
bench = importlib.import_module("benchmarks.bench_solvers")

REPLAY_KEYS = ("ours_daqp", "ours_osqp", "daqp_raw", "osqp_fresh", "ipopt_once", "ipopt_rebuilt", "cvxpy")


def _finite(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@pytest.fixture(scope="module")
def quick_result(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("bench")
    return bench.run(quick=True, out_dir=out, command="pytest quick"), out


def test_replay_rows_complete_and_finite(quick_result: tuple[dict, Path]) -> None:
    result, _ = quick_result
    assert [r["scenario"] for r in result["replay"]] == ["dynamic", "static"]
    for rep in result["replay"]:
        assert rep["n_qps"] == 3
        assert tuple(rep["solvers"]) == REPLAY_KEYS
        for key, row in rep["solvers"].items():
            for field in ("median_us", "mean_us", "p99_us", "ratio"):
                assert _finite(row[field]) and row[field] > 0, (rep["scenario"], key, field)
            assert 0 <= row["failures"] <= rep["n_qps"]
            assert row["failures"] == rep["n_qps"] or _finite(row["max_err"]), (rep["scenario"], key)
        assert rep["solvers"]["ours_daqp"]["ratio"] == pytest.approx(1.0)
        assert all(_finite(v) for v in rep["assembly"].values())
        assert rep["replay_vs_log_max_dev"] < 1e-9  # the rebuilt QPs are the simulated ones
        assert rep["exact_unavailable"] == 0


def test_scaling_rows_complete_and_finite(quick_result: tuple[dict, Path]) -> None:
    result, _ = quick_result
    cells = {(r["layout"], r["n_obstacles"]) for r in result["scaling"]}
    assert cells == {(lay, n) for lay in bench.LAYOUTS for n in bench.SCALING_N}
    for r in result["scaling"]:
        assert r["exact_unavailable"] == 0, r["exact_by"]
        assert _finite(r["assembly_us"])
        for back in ("daqp", "osqp"):
            row = r[back]
            for field in ("median_us", "mean_us", "p99_us"):
                assert _finite(row[field]), (r["layout"], r["n_obstacles"], back, field)
            assert row["failures"] == r["n_qps"] or _finite(row["max_err"])


def test_outputs_written(quick_result: tuple[dict, Path]) -> None:
    result, out = quick_result
    md = (out / "solvers.md").read_text()
    data = json.loads((out / "solvers.json").read_text())  # strict JSON: no NaN
    assert md == result["markdown"]
    for rep in data["replay"]:
        for row in rep["solvers"].values():
            assert row["label"] in md
    assert md.count("| far |") == len(bench.SCALING_N)
    assert md.count("| crowded |") == len(bench.SCALING_N)
    assert data["machine"]["cpu_count"] == os.cpu_count()
    assert set(data["machine"]["versions"]) >= {"osqp", "daqp", "casadi", "cvxpy"}


def test_cli_rejects_bad_repeats() -> None:
    with pytest.raises(SystemExit):
        bench.main(["--repeats", "0"])
