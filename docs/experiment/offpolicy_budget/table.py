"""Print this folder's per-run table and the level-1 target check from records/*.json (written by agents.collect).

Usage: python docs/experiment/offpolicy_budget/table.py [FOLDER]    (default: this script's folder)

The table and the checks are ``docs/experiment/level2_budget020/table.py``'s (which grew from this one), run with
issue 19's level-1 target: success >= 0.95, collisions 0, intervention rate <= 0.10 (default filter), every seed; a
miss is printed as how far off it is.
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

if __name__ == "__main__":
    folder = sys.argv[1] if len(sys.argv) > 1 else str(Path(__file__).parent)
    sys.argv = [sys.argv[0], folder, "--level", "L1", "--success", "0.95", "--collisions", "0",
                "--interventions", "0.10"]
    runpy.run_path(str(Path(__file__).parents[1] / "level2_budget020" / "table.py"), run_name="__main__")
