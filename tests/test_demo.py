"""The main job writes every figure and a truthful summary."""

import json

import matplotlib

matplotlib.use("Agg")

from cbf_gym.demo import RUNS, main


def test_demo_writes_figures_and_summary(tmp_path, capsys):
    assert main(["--out", str(tmp_path), "--no-video"]) == 0
    out = capsys.readouterr().out
    assert out.count("outcome=") == len(RUNS)
    summary = json.loads((tmp_path / "summary.json").read_text())
    by_run = {(s["scenario"], s["barrier"]): s for s in summary}
    assert by_run[("static", "rear_axle")]["outcome"] == "goal"
    assert by_run[("dynamic", "rear_axle")]["outcome"] == "goal"
    assert by_run[("static", "traditional")]["outcome"] in ("collision", "deadlock")
    for name, barrier in RUNS:
        for kind in ("trajectory", "controls", "clf", "slack"):
            assert (tmp_path / f"{name}_{barrier}_{kind}.png").is_file()
