"""Evaluate unfiltered runs through the *default* SafetyFilter (3 s horizon layer) with the collect protocol.

``agents.collect`` evaluates a run trained without a filter through the one-step filter (``horizon=0``); the
filtered runs of this report were evaluated through the default filter. This puts the unfiltered models through
that same default filter, on the same held-out scenes (seeds 50000-50099), with the same helper collect uses
(``agents.trials._evaluate``, ``filter_kwargs=None`` as collect passes for a default-filter run).

    python docs/experiment/lagrangian/nofilter/eval_default_filter.py OUT.json RUN_DIR [RUN_DIR ...]
"""

import json
import sys
from pathlib import Path

import yaml

from agents.residual import residual_kwargs
from agents.trials import _evaluate

out, runs = Path(sys.argv[1]), [Path(p) for p in sys.argv[2:]]
results = json.loads(out.read_text()) if out.is_file() else {}
for run in runs:
    config = yaml.safe_load((run / "config.yaml").read_text())
    for level in (1, 2):
        key = f"{run.name}/L{level}/default-filter"
        if key in results:
            continue
        results[key] = _evaluate(config["env"], str(run / "model.zip"), True, 100, 50_000,
                                 {**(config.get("env_kwargs") or {}), "level": level},
                                 bool(config.get("observe_filter")), None, residual_kwargs(config))
        out.write_text(json.dumps(results, indent=1, default=str) + "\n")
        print(key, {k: results[key][k] for k in ("success_rate", "collision_rate", "intervention_rate")}, flush=True)
