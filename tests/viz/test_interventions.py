"""Intervention records and their four figures: the data behind each picture is checked, not only that it exists."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from pathlib import Path

import gymnasium as gym
import matplotlib
import numpy as np
import pytest

import cbf_gym
from cbf_gym.safety_state import SafetyState
from cbf_gym.viz import (
    FIGURES,
    PLAN_KINDS,
    InterventionLog,
    InterventionRecord,
    correction_components,
    plan_kind_counts,
    plot_correction_histogram,
    plot_intervention_map,
    plot_plan_kinds,
    plot_rate_by_clearance,
    rate_by_clearance,
    records_from_rollout,
    save_intervention_figures,
)

matplotlib.use("Agg")
PNG = b"\x89PNG\r\n\x1a\n"


def _state(t: float = 0.0, robot: tuple[float, float, float] = (0.0, 0.0, 0.0),
           obstacles: list[tuple[float, float]] | None = None) -> SafetyState:
    pos = np.array(obstacles if obstacles is not None else [(1.0, 0.0)], dtype=float).reshape(-1, 2)
    return SafetyState(time=t, robot=np.array(robot), goal=np.array([3.0, 0.0, 0.0]), robot_radius=0.25,
                       lookahead=0.15, obstacle_positions=pos, obstacle_velocities=np.zeros_like(pos),
                       obstacle_radii=np.full(len(pos), 0.4), previous_action=np.zeros(2), walls=None,
                       v_max=2.0, omega_max=1.5, dt=0.1)


def _info(intervened: bool, plan: str = "qp") -> dict[str, object]:
    proposed = np.array([2.0, 0.0])
    executed = np.array([0.5, 0.3]) if intervened else proposed
    return {"filter_proposed": proposed, "filter_executed": executed,
            "filter_correction": float(np.linalg.norm(executed - proposed)), "filter_intervened": intervened,
            "filter_plan": plan}


@pytest.fixture(scope="module")
def rollout() -> tuple[list[InterventionRecord], list[dict[str, object]], list[SafetyState]]:
    """Two short filtered episodes at level 2 under random proposals (the horizon layer on: all plan kinds)."""
    env = cbf_gym.SafetyFilter(gym.make("cbf_gym/UnicycleNav-v0", level=2, max_episode_steps=40))
    rng = np.random.default_rng(0)
    log, infos, states = InterventionLog(), [], []
    for seed in (0, 1):
        env.reset(seed=seed)
        done = False
        while not done:
            state = env.unwrapped.safety_state()
            _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
            log.add(state, info)
            infos.append(info)
            states.append(state)
            done = terminated or truncated
    env.close()
    return log.records, infos, states


def test_records_hold_what_the_info_and_state_said(rollout) -> None:
    records, infos, states = rollout
    assert len(records) == len(infos) and len({r.episode for r in records}) == 2
    assert [r.step for r in records if r.episode == 0] == list(range(sum(r.episode == 0 for r in records)))
    for r, info, s in zip(records, infos, states, strict=True):
        assert r.intervened == info["filter_intervened"] and r.plan == info["filter_plan"]
        assert r.proposed == tuple(info["filter_proposed"]) and r.executed == tuple(info["filter_executed"])
        assert r.correction == info["filter_correction"] and r.time == s.time
        assert (r.x, r.y) == (s.robot[0], s.robot[1])
        gaps = [math.dist(s.robot_centre, o) - ro - s.robot_radius
                for o, ro in zip(s.obstacle_positions, s.obstacle_radii, strict=True)]
        assert r.clearance == pytest.approx(min(gaps), abs=1e-12)
    assert any(r.intervened for r in records) and not all(r.intervened for r in records)
    # the same records from lists, one episode at a time
    first = [k for k, r in enumerate(records) if r.episode == 0]
    again = records_from_rollout([states[k] for k in first], [infos[k] for k in first])
    assert [(r.x, r.y, r.plan, r.clearance) for r in again] == [(records[k].x, records[k].y, records[k].plan,
                                                                  records[k].clearance) for k in first]


def test_the_figures_show_the_data(rollout) -> None:
    records, infos, _ = rollout
    n_hit = sum(bool(i["filter_intervened"]) for i in infos)
    ax = plot_intervention_map(records)
    (points,) = [c for c in ax.collections if c.get_gid() == "interventions"]
    assert len(points.get_offsets()) == n_hit
    hit = [r for r in records if r.intervened]
    np.testing.assert_allclose(points.get_offsets(), [(r.x, r.y) for r in hit])
    np.testing.assert_allclose(points.get_array(), [r.correction for r in hit])
    assert ax.get_xlabel() == "x [m]" and ax.get_ylabel() == "y [m]"

    dv_ax, dw_ax = plot_correction_histogram(records)
    for a in (dv_ax, dw_ax):
        assert sum(p.get_height() for p in a.patches) == n_hit
    assert "[m/s]" in dv_ax.get_xlabel() and "[rad/s]" in dw_ax.get_xlabel()
    dv, dw = correction_components(records)
    np.testing.assert_allclose(dv, [r.executed[0] - r.proposed[0] for r in hit])
    np.testing.assert_allclose(dw, [r.executed[1] - r.proposed[1] for r in hit])

    bins = rate_by_clearance(records)
    assert bins.steps.sum() == len(infos) and bins.interventions.sum() == n_hit
    rate_ax = plot_rate_by_clearance(records)
    np.testing.assert_allclose([p.get_height() for p in rate_ax.patches], np.nan_to_num(bins.rate))
    assert sorted(int(t.get_text()[2:]) for t in rate_ax.texts) == sorted(bins.steps.tolist())
    assert "[m]" in rate_ax.get_xlabel()

    _, counts = plan_kind_counts(records, bin_seconds=1.0)
    assert sum(c.sum() for c in counts.values()) == len(infos)
    assert {k: int(c.sum()) for k, c in counts.items() if c.sum()} == Counter(str(i["filter_plan"]) for i in infos)
    top, bottom = plot_plan_kinds(records)
    assert sum(len(c.get_paths()) for c in top.collections) == len(infos)  # one span per step in the raster
    shares = np.array([p.get_height() for p in bottom.patches]).reshape(len(PLAN_KINDS), -1)
    for kind, row in zip(PLAN_KINDS, shares, strict=True):
        np.testing.assert_allclose(row, counts[kind] / np.maximum(sum(counts.values()), 1))
    assert bottom.get_xlabel() == "episode time [s]"
    import matplotlib.pyplot as plt

    plt.close("all")


def test_save_writes_four_pngs(rollout, tmp_path: Path) -> None:
    records, _, _ = rollout
    paths = save_intervention_figures(records, tmp_path / "figs")
    assert list(paths) == list(FIGURES)
    for name, path in paths.items():
        assert path == tmp_path / "figs" / f"{name}.png"
        data = path.read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000
    with pytest.raises(ValueError, match="at least one"):
        save_intervention_figures([], tmp_path)


def test_log_starts_a_new_episode_after_a_reset() -> None:
    log = InterventionLog()
    for t in (0.0, 0.1, 0.2, 0.0, 0.1):
        log.add(_state(t), _info(False))
    assert [(r.episode, r.step) for r in log] == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1)]
    log.add(_state(0.2), _info(True), episode=7)
    assert (log.records[-1].episode, log.records[-1].step, len(log)) == (7, 0, 6)


def test_unfiltered_info_gives_empty_but_valid_figures(tmp_path: Path) -> None:
    log = InterventionLog()
    for k in range(5):
        log.add(_state(0.1 * k, robot=(0.2 * k, 0.0, 0.0), obstacles=[]), {"cost": 0.0})
    r = log.records[0]
    assert math.isnan(r.proposed[0]) and r.correction == 0.0 and not r.intervened and r.plan == "none"
    assert r.clearance == math.inf and rate_by_clearance(log.records).steps[-1] == 5
    assert all(p.stat().st_size > 0 for p in save_intervention_figures(log.records, tmp_path).values())


def test_clearance_bins_edges() -> None:
    recs = [InterventionRecord.from_step(_state(obstacles=[(x, 0.0)]), _info(hit))
            for x, hit in ((0.5, True), (0.95, True), (1.05, False), (9.0, False))]
    # disc centre at 0.15, radii 0.25 + 0.4: clearance = x - 0.8
    assert [round(r.clearance, 9) for r in recs] == [-0.3, 0.15, 0.25, 8.2]
    recs[2] = dataclasses.replace(recs[2], clearance=0.25)  # exactly on an edge: the upper bin
    bins = rate_by_clearance(recs)
    assert bins.steps.tolist() == [1, 1, 1, 0, 0, 0, 0, 0, 0, 1]
    assert bins.interventions.tolist() == [1, 1, 0, 0, 0, 0, 0, 0, 0, 0]
    assert bins.rate[0] == 1.0 and math.isnan(bins.rate[3])
    assert rate_by_clearance(recs, edges=(0.0, 0.25)).steps.tolist() == [2]  # last bin closed; outside: not counted
    with pytest.raises(ValueError, match="increasing"):
        rate_by_clearance(recs, edges=(1.0, 0.0))


def test_the_docs_examples_are_written(tmp_path: Path) -> None:
    from cbf_gym.viz import intervention_examples

    paths = intervention_examples(tmp_path, episodes=2, env_kwargs={"level": 2, "max_episode_steps": 40}, frames=1)
    assert set(paths) == {*FIGURES, "filter_overlay"}
    assert all(p.read_bytes().startswith(PNG) for p in paths.values())
