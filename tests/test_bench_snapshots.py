"""Smoke test of benchmarks/decide_snapshots.py: a recorded call replays to the same arrays (timings never asserted)."""

from __future__ import annotations

import importlib
import pickle
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # benchmarks/ is not part of the installed package
    sys.path.insert(0, str(ROOT))


def test_replay_reproduces_the_recorded_run_and_compare_catches_a_change(tmp_path, capsys):
    snapshots = importlib.import_module("benchmarks.decide_snapshots")
    rec, ref = tmp_path / "calls.pkl", tmp_path / "ref.pkl"
    snapshots.record(level=2, n=4, steps=12, every=4, seed=3, out=rec)
    assert len(pickle.loads(rec.read_bytes())["snapshots"]) == 3
    snapshots.replay(rec, reps=2, save=ref, compare=None)
    snapshots.replay(rec, reps=1, save=None, compare=ref)
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("arrays differing from") and last.endswith(": 0")
    outputs = pickle.loads(ref.read_bytes())
    outputs[1][0] = outputs[1][0] + 1.0  # a changed kernel: one array off
    ref.write_bytes(pickle.dumps(outputs))
    snapshots.replay(rec, reps=1, save=None, compare=ref)
    assert capsys.readouterr().out.strip().endswith(": 1")
    assert all(isinstance(a, np.ndarray) for a in outputs[0])
