"""The main job: reproduce the paper's two scenarios and write their figures and summaries.

Run ``python -m cbf_gym.demo --out results`` (``make demo`` does it in a fresh virtual environment).
For each scenario it writes the paper's figures as PNG (trajectory with obstacles, start and goal;
v and ω with their bounds dashed; V(t); δ(t); clearance) and prints one summary line: outcome, time to
goal, minimum clearance, mean and p99 solve time. The static scenario is also run with the
traditional centre-point CBF and the fixed-speed HOCBF, the baselines the paper argues against.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

from cbf_gym.control.trajectory import Trajectory
from cbf_gym.envs.simulation import simulate
from cbf_gym.params import Params, SolverParams
from cbf_gym.viz.plots import save_paper_figures
from cbf_gym.world.scenarios import paper_dynamic, paper_static

__all__ = ["main", "run_paper"]

RUNS: tuple[tuple[str, str], ...] = (
    ("static", "rear_axle"),
    ("static", "traditional"),
    ("static", "hocbf"),
    ("dynamic", "rear_axle"),
    ("dynamic", "traditional"),
)


def run_paper(backend: str = "daqp") -> list[Trajectory]:
    """Simulate every (scenario, barrier) pair of :data:`RUNS`.

    Args:
        backend: QP back end (``"daqp"`` or ``"osqp"``).

    Returns:
        The trajectories, in the order of :data:`RUNS`.
    """
    params = Params(solver=SolverParams(backend=backend))
    scenes = {"static": paper_static, "dynamic": paper_dynamic}
    return [simulate(scenes[name](), params=params, barrier=barrier) for name, barrier in RUNS]


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point.

    Args:
        argv: Arguments (default: ``sys.argv[1:]``).

    Returns:
        Exit status (0 when the rear-axle controller reached the goal safely in both scenarios).
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results"), help="output folder")
    parser.add_argument("--backend", choices=("daqp", "osqp"), default="daqp", help="QP back end")
    parser.add_argument("--no-video", action="store_true", help="skip the GIF of the dynamic scenario")
    args = parser.parse_args(argv)

    trajectories = run_paper(args.backend)
    args.out.mkdir(parents=True, exist_ok=True)
    summaries = []
    for tr in trajectories:
        save_paper_figures(tr, args.out)
        summaries.append(tr.summary())
        print(tr.summary_line())
    (args.out / "summary.json").write_text(json.dumps(summaries, indent=2) + "\n")
    if not args.no_video:
        _write_video(args.out / "dynamic_scenario.gif")
    ok = all(tr.outcome == "goal" for tr in trajectories if tr.barrier == "rear_axle")
    print(f"figures and summary.json written to {args.out}/")
    return 0 if ok else 1


def _write_video(path: Path) -> None:
    """GIF of the paper's controller in the dynamic scenario, with what the filter did drawn on every frame."""
    import gymnasium as gym
    import numpy as np

    from cbf_gym.viz.media import record_rollout
    from cbf_gym.wrappers import SafetyFilter

    # the paper's controller: the CLF-CBF-QP fed the previous control as its proposal
    env = SafetyFilter(gym.make("cbf_gym/PaperDynamic-v0", render_mode="rgb_array"), clf=True, sampled_data=False,
                       render_overlay=True)
    u_max = env.params.robot.u_max

    def previous_control(_: object) -> np.ndarray:
        return (env.unwrapped.safety_state().previous_action / u_max).astype(np.float32)

    try:
        frames = record_rollout(env, previous_control, path)
    finally:
        env.close()
    print(f"video ({frames} frames) written to {path}")


if __name__ == "__main__":
    raise SystemExit(main())
