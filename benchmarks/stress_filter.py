"""Safety, measured: the one-step filter against the horizon layer, same seeds, adversarial proposals.

For each setting of ``cbf_gym/UnicycleNav-v0`` (levels 0, 1, 2, level 2 with obstacles <= 0.25 m/s, level 2
with waypoint-loop traffic whose corners no predictor can know, and level 2's scenes with every obstacle circling a
point under 1 m/s: a user-defined model, :mod:`benchmarks.curving`) and each proposal policy of
:mod:`agents.adversarial` (random, ram, reverse-ram, reverse-turn, bang-bang), runs N episodes through
``SafetyFilter(horizon=0)`` (the paper's one-step filter) and ``SafetyFilter(horizon=T)`` (the layer) on the
same seeds. Collisions are the env's own during-step geometry check. For every collision of the layer the
escape oracle (:mod:`cbf_gym.control.escape`, true obstacle futures) says whether an escape existed at the
collision step, at the first infeasible step and 0.5 s / 1 s / 2 s before it. Reported, never asserted.

Usage::

    python benchmarks/stress_filter.py [--episodes 100] [--settings 0 1 2 2-slow waypoints]
        [--policies random ram reverse-ram reverse-turn bang-bang] [--horizon 3] [--workers 2]
        (settings also: circling)
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym

import cbf_gym  # noqa: F401  (registers the envs)
from agents.adversarial import POLICIES, make_policy
from benchmarks.curving import circling_scene
from cbf_gym import SafetyFilter
from cbf_gym.control.escape import EscapeOracle, escape_report, obstacle_track
from cbf_gym.params import Params

ENV_ID = "cbf_gym/UnicycleNav-v0"
SETTINGS: dict[str, dict[str, Any]] = {
    "0": {"level": 0},
    "1": {"level": 1},
    "2": {"level": 2},
    "2-slow": {"level": 2, "max_speed": 0.25},  # the reference study's slow traffic
    "waypoints": {"level": 2, "motion": "waypoints"},  # loops whose corners the predictor cannot know
    "circling": {"level": 2, "curving": True},  # a user-defined model circling a point (benchmarks/curving.py)
}
PREDICTABLE = ("0", "1", "2", "2-slow")
MODES = ("one-step", "layer")
ORACLE_MOMENTS = ("collision", "first_infeasible", "0.5s", "1s", "2s")


@dataclass
class Cell:
    """One (setting, policy, mode) measurement."""

    setting: str
    policy: str
    mode: str
    horizon: float
    episodes: int
    seeds: str
    collisions: int = 0
    collision_rate: float = 0.0
    success_rate: float = 0.0
    intervention_rate: float = 0.0
    mean_correction: float = 0.0
    infeasible_step_rate: float = 0.0
    plan_counts: dict[str, int] = field(default_factory=dict)
    episodes_all_verified: int = 0
    collisions_all_verified: int = 0
    step_median_us: float = math.nan
    step_p99_us: float = math.nan
    collided: list[dict[str, Any]] = field(default_factory=list)
    seconds: float = 0.0


def _last_infeasible_run_start(feasible: list[bool], upto: int) -> int | None:
    k = upto
    while k >= 0 and feasible[k]:
        k -= 1
    if k < 0:
        return None
    while k > 0 and not feasible[k - 1]:
        k -= 1
    return k


def run_cell(setting: str, policy: str, mode: str, episodes: int, seed: int, horizon: float,
             oracle: bool, hold_refresh: float | None = None) -> Cell:
    """Measure one cell (seeds ``seed … seed + episodes − 1``; ``hold_refresh`` [s] overrides the layer's)."""
    t0 = time.perf_counter()
    hz = 0.0 if mode == "one-step" else horizon
    times: list[float] = []

    def make(ep: int) -> SafetyFilter:
        kwargs = SETTINGS[setting]
        base = gym.make(ENV_ID, scenario=circling_scene(ep)) if kwargs.get("curving") else gym.make(ENV_ID, **kwargs)
        params = None
        if hold_refresh is not None:
            p = base.unwrapped.params
            params = Params(robot=p.robot, controller=p.controller, sim=p.sim, solver=p.solver,
                            horizon=p.horizon.replace(hold_refresh=hold_refresh))
        made = SafetyFilter(base, horizon=hz, params=params)
        inner = made.filter

        def timed(action: Any) -> Any:
            t = time.perf_counter()
            out = inner(action)
            times.append(time.perf_counter() - t)
            return out

        made.filter = timed  # type: ignore[method-assign]
        return made

    env = make(seed)
    cell = Cell(setting, policy, mode, hz, episodes, f"{seed}…{seed + episodes - 1}")
    orc = EscapeOracle.for_env(env, horizon=3.0) if oracle else None
    steps = inter = infeasible = successes = 0
    corr = 0.0
    plans: dict[str, int] = {}
    for ep in range(seed, seed + episodes):
        if SETTINGS[setting].get("curving"):
            env = make(ep)
        pi = make_policy(policy, env, ep)
        obs, _ = env.reset(seed=ep)
        world = env.unwrapped._world
        obstacles0 = copy.deepcopy(world.obstacles)
        poses, feasible = [], []
        collision_step = None
        while True:
            poses.append(world.state)
            action, _ = pi.predict(obs)
            obs, _, term, trunc, info = env.step(action)
            feasible.append(bool(info["filter_feasible"]))
            plans[info["filter_plan"]] = plans.get(info["filter_plan"], 0) + 1
            steps += 1
            inter += int(info["filter_intervened"])
            infeasible += int(not info["filter_feasible"])
            corr += info["filter_correction"]
            if info["collision"] and collision_step is None:
                collision_step = len(poses) - 1
            if term or trunc:
                break
        successes += int(info["is_success"])
        verified = mode == "layer" and info["filter_episode_unverified"] == 0
        cell.episodes_all_verified += int(verified)
        if collision_step is not None:
            cell.collisions += 1
            cell.collisions_all_verified += int(verified)
            rec: dict[str, Any] = {"seed": ep, "step": collision_step, "unverified": info["filter_episode_unverified"],
                                   "penetration_m": info["min_clearance"]}
            if orc is not None and mode == "layer":
                track = obstacle_track(obstacles0, collision_step + orc.steps + 1, world.dt)
                rec["escape"] = escape_report(orc, np.array(poses), track, world.obstacles.radii, world.walls,
                                              collision_step, _last_infeasible_run_start(feasible, collision_step))
            cell.collided.append(rec)
    env.close()
    n = max(steps, 1)
    cell.collision_rate = cell.collisions / episodes
    cell.success_rate = successes / episodes
    cell.intervention_rate = inter / n
    cell.mean_correction = corr / n
    cell.infeasible_step_rate = infeasible / n
    cell.plan_counts = plans
    cell.step_median_us = float(np.median(times)) * 1e6
    cell.step_p99_us = float(np.percentile(times, 99)) * 1e6
    cell.seconds = time.perf_counter() - t0
    return cell


def cost_run(episodes: int, seed: int, horizon: float, setting: str = "2", policy: str = "random") -> dict[str, Any]:
    """Per-step cost of ``filter()``, one-step vs layer, interleaved episode by episode on the same seeds.

    Returns medians / p99 [µs] of both and their ratio, and the layer's cost per plan kind.
    """
    envs = {m: SafetyFilter(gym.make(ENV_ID, **SETTINGS[setting]), horizon=0.0 if m == "one-step" else horizon)
            for m in MODES}
    times: dict[str, list[float]] = {m: [] for m in MODES}
    by_kind: dict[str, list[float]] = {}
    for ep in range(seed, seed + episodes):
        for mode, env in envs.items():
            pi = make_policy(policy, env, ep)
            obs, _ = env.reset(seed=ep)
            while True:
                action, _ = pi.predict(obs)
                t = time.perf_counter()
                safe, finfo = env.filter(action)
                dt = time.perf_counter() - t
                times[mode].append(dt)
                if mode == "layer":
                    by_kind.setdefault(finfo["filter_plan"], []).append(dt)
                obs, _, term, trunc, _ = env.env.step(safe.astype(np.float32))
                if term or trunc:
                    break
    out: dict[str, Any] = {"setting": setting, "policy": policy, "episodes": episodes, "horizon": horizon}
    for mode in MODES:
        out[f"{mode}_median_us"] = float(np.median(times[mode])) * 1e6
        out[f"{mode}_p99_us"] = float(np.percentile(times[mode], 99)) * 1e6
        out[f"{mode}_mean_us"] = float(np.mean(times[mode])) * 1e6
        out[f"{mode}_steps"] = len(times[mode])
    out["median_ratio"] = out["layer_median_us"] / out["one-step_median_us"]
    out["mean_ratio"] = out["layer_mean_us"] / out["one-step_mean_us"]
    out["layer_by_kind"] = {k: {"steps": len(v), "median_us": float(np.median(v)) * 1e6,
                                "p99_us": float(np.percentile(v, 99)) * 1e6} for k, v in by_kind.items()}
    return out


def _pair(cells: list[Cell]) -> dict[tuple[str, str], dict[str, Cell]]:
    out: dict[tuple[str, str], dict[str, Cell]] = {}
    for c in cells:
        out.setdefault((c.setting, c.policy), {})[c.mode] = c
    return out


def report(cells: list[Cell]) -> str:
    """Markdown: the side-by-side table, the oracle's verdicts and the claims."""
    lines = ["| setting | policy | episodes | collisions one-step | collisions layer | intervention one-step "
             "| intervention layer | mean correction one-step / layer | layer plans qp / searched / backup / none "
             "| step median one-step / layer [µs] | step p99 one-step / layer [µs] |",
             "|" + "---|" * 11]
    for (setting, policy), m in _pair(cells).items():
        a, b = m.get("one-step"), m.get("layer")
        if b is None:
            continue
        pc = b.plan_counts
        total = max(sum(pc.values()), 1)
        kinds = " / ".join(f"{pc.get(k, 0) / total:.1%}" for k in ("qp", "searched", "backup", "none"))
        if a is None:  # a layer-only run
            lines.append(
                f"| {setting} | {policy} | {b.episodes} | — | {b.collision_rate:.1%} ({b.collisions}) | — "
                f"| {b.intervention_rate:.1%} | — / {b.mean_correction:.3f} | {kinds} | — / {b.step_median_us:.0f} "
                f"| — / {b.step_p99_us:.0f} |")
            continue
        lines.append(
            f"| {setting} | {policy} | {a.episodes} | {a.collision_rate:.1%} ({a.collisions}) "
            f"| {b.collision_rate:.1%} ({b.collisions}) | {a.intervention_rate:.1%} | {b.intervention_rate:.1%} "
            f"| {a.mean_correction:.3f} / {b.mean_correction:.3f} | {kinds} "
            f"| {a.step_median_us:.0f} / {b.step_median_us:.0f} | {a.step_p99_us:.0f} / {b.step_p99_us:.0f} |")
    lines += ["", "Layer collisions and the oracle's verdict (escape existed? at the collision step, the first "
              "infeasible step, 0.5 s / 1 s / 2 s before):", ""]
    unavoidable = total_coll = 0
    for c in cells:
        if c.mode != "layer":
            continue
        for rec in c.collided:
            total_coll += 1
            esc = rec.get("escape", {})
            if esc.get("1s") is False:
                unavoidable += 1
            verdict = ", ".join(f"{k}: {esc.get(k)}" for k in ORACLE_MOMENTS) if esc else "no oracle"
            lines.append(f"- {c.setting} / {c.policy}, seed {rec['seed']}, step {rec['step']}, unverified steps "
                         f"{rec['unverified']:.0f}: {verdict}")
    if not total_coll:
        lines.append("- none")
    verified = sum(c.episodes_all_verified for c in cells if c.mode == "layer" and c.setting in PREDICTABLE)
    bad = sum(c.collisions_all_verified for c in cells if c.mode == "layer" and c.setting in PREDICTABLE)
    lines += ["", f"Layer collisions with no escape 1 s before impact (within the oracle's search): "
              f"{unavoidable} of {total_coll}.",
              f"Episodes with a verified plan on every step, predictable motion: {verified}, of which collided: {bad}."]
    return "\n".join(lines)


def chart(cells: list[Cell], path: Path) -> None:
    """Grouped bar chart of collision rates, one-step vs layer, per (setting, policy)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pairs = [(k, m) for k, m in _pair(cells).items() if "one-step" in m and "layer" in m]
    if not pairs:
        return
    x = np.arange(len(pairs))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * len(pairs) + 2), 4.0))
    ax.bar(x - 0.2, [100 * m["one-step"].collision_rate for _, m in pairs], 0.4, label="one-step filter (horizon=0)")
    ax.bar(x + 0.2, [100 * m["layer"].collision_rate for _, m in pairs], 0.4,
           label=f"horizon layer (T = {pairs[0][1]['layer'].horizon:g} s)")
    ax.set_xticks(x, [f"{s}\n{p}" for (s, p), _ in pairs], fontsize=7, rotation=60)
    ax.set_ylabel("episodes with a collision [%]")
    ax.set_title(f"Stress test, {pairs[0][1]['layer'].episodes} episodes per bar, same seeds")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write(cells: list[Cell], args: argparse.Namespace, elapsed: float) -> str:
    """Write ``stress.md``, ``stress.json`` and ``stress.png``; return the markdown."""
    order = {(s, p, m): i for i, (s, p, m) in enumerate(
        (s, p, m) for s in SETTINGS for p in POLICIES for m in MODES)}
    cells = sorted(cells, key=lambda c: order.get((c.setting, c.policy, c.mode), 0))
    header = (f"Stress test: {args.episodes} episodes per cell (seeds {args.seed}…{args.seed + args.episodes - 1}), "
              f"layer horizon T = {args.horizon:g} s, {platform.processor() or platform.machine()}, "
              f"{os.cpu_count()} CPUs shared with other jobs (timings are noisy), {elapsed:.0f} s in all.\n"
              f"Settings: {json.dumps(SETTINGS)}\n")
    md = header + "\n" + report(cells) + "\n"
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "stress.md").write_text(md)
    (args.out / "stress.json").write_text(json.dumps([asdict(c) for c in cells], indent=1) + "\n")
    chart(cells, args.out / "stress.png")
    return md


def main(argv: list[str] | None = None) -> int:
    """Run the protocol (results rewritten after every finished cell)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=list(POLICIES))
    parser.add_argument("--modes", nargs="+", default=list(MODES), choices=list(MODES))
    parser.add_argument("--horizon", type=float, default=3.0)
    parser.add_argument("--hold-refresh", type=float, default=None,
                        help="the layer's HorizonParams.hold_refresh [s] (default: the env's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-oracle", action="store_true", help="skip the escape oracle on layer collisions")
    parser.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    parser.add_argument("--merge", nargs="+", type=Path, default=None, metavar="JSON",
                        help="only merge earlier stress.json files (later ones replace equal cells) and report")
    parser.add_argument("--cost", type=int, default=0, metavar="EPISODES",
                        help="only measure the per-step cost (level 2, random), one-step vs layer interleaved")
    args = parser.parse_args(argv)
    if args.merge:
        merged: dict[tuple[str, str, str], Cell] = {}
        for path in args.merge:
            for raw in json.loads(path.read_text()):
                c = Cell(**raw)
                merged[(c.setting, c.policy, c.mode)] = c
        cells = list(merged.values())
        args.episodes = max(c.episodes for c in cells)
        print(write(cells, args, sum(c.seconds for c in cells)))
        return 0
    if args.cost:
        res = cost_run(args.cost, args.seed, args.horizon)
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "stress_cost.json").write_text(json.dumps(res, indent=1) + "\n")
        print(json.dumps(res, indent=1))
        return 0
    jobs = [(s, p, m) for s in args.settings for p in args.policies for m in args.modes]
    t0 = time.perf_counter()
    cells: list[Cell] = []
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [pool.submit(run_cell, s, p, m, args.episodes, args.seed, args.horizon, not args.no_oracle,
                               args.hold_refresh) for s, p, m in jobs]
        for f in as_completed(futures):
            cells.append(f.result())
            c = cells[-1]
            print(f"{c.setting:>9} {c.policy:>12} {c.mode:>8}: collisions {c.collision_rate:6.1%}, "
                  f"intervention {c.intervention_rate:5.1%}, {c.seconds:.0f} s", flush=True)
            write(cells, args, time.perf_counter() - t0)
    print(write(cells, args, time.perf_counter() - t0))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
