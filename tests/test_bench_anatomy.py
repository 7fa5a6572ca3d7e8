"""Smoke test of benchmarks/intervention_anatomy.py: its split of the steps is consistent (figures never asserted)."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # benchmarks/ is not part of the installed package
    sys.path.insert(0, str(ROOT))


@pytest.mark.parametrize("residual", [None, {"base": "clf", "scale": 0.5}])
def test_anatomy_splits_every_intervention_once(residual):
    anatomy = importlib.import_module("benchmarks.intervention_anatomy").anatomy
    # level 2's dense traffic: the navigation controller (alone or as the residual's base) is corrected there
    out = anatomy("zero" if residual else "clf", episodes=2, seed=50_000, level=2, residual=residual)
    assert out["steps"] > 0 and 0.0 < out["intervention_rate"] <= 1.0
    assert sum(out["plan_share_of_interventions"].values()) == pytest.approx(1.0)
    assert out["intervened_correction_median"] > 0
    assert 0.0 <= out["proposed_reverse_share"] <= 1.0
