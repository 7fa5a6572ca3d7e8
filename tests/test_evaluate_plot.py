"""``python -m agents.evaluate ... --plot DIR``: the four intervention figures of the evaluated episodes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import matplotlib
import pytest

import agents.evaluate as evaluate_module
from agents.evaluate import main as evaluate_main
from cbf_gym.viz import FIGURES, rate_by_clearance

matplotlib.use("Agg")
PNG = b"\x89PNG\r\n\x1a\n"
ARGS = ["--env", "cbf_gym/UnicycleNav-v0", "--policy", "random", "--episodes", "2", "--level", "2",
        "--env-kwargs", "max_episode_steps=30", "--seed", "3", "--no-progress"]


def _measured(path: Path) -> dict[str, object]:
    summary = json.loads(path.read_text())
    return {k: v for k, v in summary.items() if not k.startswith("solve_time")}  # wall-clock times differ


def test_plot_writes_the_four_figures_of_the_evaluated_steps(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    seen: list[list[object]] = []
    real = evaluate_module.save_intervention_figures

    def spy(records, out_dir):  # type: ignore[no-untyped-def]
        seen.append(list(records))
        return real(records, out_dir)

    monkeypatch.setattr(evaluate_module, "save_intervention_figures", spy)
    out = tmp_path / "plots"
    assert evaluate_main([*ARGS, "--plot", str(out), "--json", str(tmp_path / "a.json"),
                          "--csv", str(tmp_path / "a.csv")]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{name}.png" for name in FIGURES)
    printed = capsys.readouterr().out
    for name in FIGURES:
        data = (out / f"{name}.png").read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000
        assert f"wrote {out / name}.png" in printed
    # the data behind the figures is the evaluation's: every step, the same interventions per episode
    (records,) = seen
    with (tmp_path / "a.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(records) == sum(int(r["steps"]) for r in rows)
    for episode, row in enumerate(rows):
        mine = [r for r in records if r.episode == episode]
        assert len(mine) == int(row["steps"])
        assert sum(r.intervened for r in mine) == int(row["interventions"])
        assert sum(r.correction for r in mine) == pytest.approx(float(row["correction_sum"]))
    bins = rate_by_clearance(records)
    assert bins.steps.sum() == len(records)
    assert bins.interventions.sum() == sum(int(r["interventions"]) for r in rows) > 0


def test_plot_changes_nothing_that_is_measured(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(evaluate_module, "save_intervention_figures", lambda records, out_dir: {})  # log, don't draw
    assert evaluate_main([*ARGS, "--plot", str(tmp_path), "--json", str(tmp_path / "a.json")]) == 0
    assert evaluate_main([*ARGS, "--json", str(tmp_path / "b.json")]) == 0
    assert _measured(tmp_path / "a.json") == _measured(tmp_path / "b.json")


def test_plot_without_the_filter_still_writes_the_figures(tmp_path: Path) -> None:
    out = tmp_path / "off"
    assert evaluate_main([*ARGS[:4], "--episodes", "1", "--filter", "off", "--env-kwargs", "max_episode_steps=10",
                          "--no-progress", "--plot", str(out)]) == 0
    assert all((out / f"{name}.png").stat().st_size > 0 for name in FIGURES)
