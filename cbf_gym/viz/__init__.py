"""Views that only read data: figures of trajectories and interventions, env frames, filter overlays, animations.

Imports nothing of :mod:`cbf_gym.envs` (``media`` drives an env through gym's public API). The names below import
no drawing library: matplotlib and Pillow load on the first figure or frame.
"""

from cbf_gym.viz.examples import intervention_examples
from cbf_gym.viz.intervention_figures import (
    FIGURES,
    plot_correction_histogram,
    plot_intervention_map,
    plot_plan_kinds,
    plot_rate_by_clearance,
    save_intervention_figures,
)
from cbf_gym.viz.interventions import (
    PLAN_KINDS,
    ClearanceBins,
    InterventionLog,
    InterventionRecord,
    correction_components,
    plan_kind_counts,
    rate_by_clearance,
    records_from_rollout,
)
from cbf_gym.viz.overlay import action_path, draw_filter_overlay
from cbf_gym.viz.rendering import View

__all__ = [
    "FIGURES",
    "PLAN_KINDS",
    "ClearanceBins",
    "InterventionLog",
    "InterventionRecord",
    "View",
    "action_path",
    "correction_components",
    "draw_filter_overlay",
    "intervention_examples",
    "plan_kind_counts",
    "plot_correction_histogram",
    "plot_intervention_map",
    "plot_plan_kinds",
    "plot_rate_by_clearance",
    "rate_by_clearance",
    "records_from_rollout",
    "save_intervention_figures",
]
