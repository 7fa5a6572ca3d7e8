"""The logged trajectory of one closed-loop run: a plain data object that :mod:`cbf_gym.viz.plots` draws.

Written by :func:`cbf_gym.simulate` (:mod:`cbf_gym.envs.simulation`); read by the plots and the tests.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Trajectory"]

_STALL_SPEED = 0.05  # [m/s] below this at t_max the run counts as a deadlock


@dataclass(frozen=True)
class Trajectory:
    """Everything logged in one closed-loop run (T control steps).

    Attributes:
        scenario: Scene name.
        barrier: CBF kind used.
        t: Times of the T+1 logged states [s].
        states: Rear-axle poses, (T+1, 3) [m, m, rad].
        u: Applied controls, (T, 2) [m/s, rad/s].
        V: CLF value at each step's start, (T,).
        delta: CLF slack δ, (T,).
        h: Barrier values of every obstacle at each step's start, (T, N).
        clearance: Minimum signed clearance to each obstacle during each step, (T, N) [m].
        obstacle_positions: Obstacle centres, (T+1, N, 2) [m].
        obstacle_radii: (N,) [m].
        status: Solver status per step (strings), length T.
        solve_time: Solver wall time per step, (T,) [s].
        goal: Goal pose [m, m, rad].
        reached: Whether the rear axle came within the goal tolerance.
        time_to_goal: Time of arrival [s], NaN if never.
        robot_radius: [m].
        lookahead: l [m].
        v_max: [m/s].
        omega_max: [rad/s].
    """

    scenario: str
    barrier: str
    t: NDArray[np.float64]
    states: NDArray[np.float64]
    u: NDArray[np.float64]
    V: NDArray[np.float64]
    delta: NDArray[np.float64]
    h: NDArray[np.float64]
    clearance: NDArray[np.float64]
    obstacle_positions: NDArray[np.float64]
    obstacle_radii: NDArray[np.float64]
    status: tuple[str, ...]
    solve_time: NDArray[np.float64]
    goal: NDArray[np.float64]
    reached: bool
    time_to_goal: float
    robot_radius: float
    lookahead: float
    v_max: float
    omega_max: float

    @property
    def min_clearance(self) -> float:
        """Smallest clearance to any obstacle over the run [m] (+inf without obstacles)."""
        return float(self.clearance.min()) if self.clearance.size else float("inf")

    @property
    def collided(self) -> bool:
        """Whether the robot disc ever overlapped an obstacle disc (by more than 1 µm)."""
        return self.min_clearance < -1e-6

    @property
    def final_error(self) -> float:
        """Rear-axle distance to the goal at the end [m]."""
        return float(np.hypot(*(self.states[-1, :2] - self.goal[:2])))

    @property
    def outcome(self) -> str:
        """``"goal"``, ``"collision"``, ``"deadlock"`` (stalled short of the goal) or ``"timeout"``."""
        if self.collided:
            return "collision"
        if self.reached:
            return "goal"
        if self.u.size and np.abs(self.u[-10:, 0]).max() < _STALL_SPEED:
            return "deadlock"
        return "timeout"

    @property
    def solver_failures(self) -> int:
        """Steps whose QP was not solved."""
        return sum(s != "solved" for s in self.status)

    def summary(self) -> dict[str, float | str | int]:
        """The one-line figures: outcome, time to goal, clearance, solve times."""
        st = self.solve_time * 1e6
        return {
            "scenario": self.scenario,
            "barrier": self.barrier,
            "outcome": self.outcome,
            "time_to_goal_s": round(self.time_to_goal, 2) if self.reached else float("nan"),
            "final_error_m": round(self.final_error, 4),
            "min_clearance_m": round(self.min_clearance, 4),
            "max_slack": round(float(np.max(self.delta)), 4) if self.delta.size else 0.0,
            "solver_failures": self.solver_failures,
            "solve_mean_us": round(float(st.mean()), 1) if st.size else float("nan"),
            "solve_p99_us": round(float(np.percentile(st, 99)), 1) if st.size else float("nan"),
        }

    def summary_line(self) -> str:
        """:meth:`summary` as one human-readable line."""
        s = self.summary()
        ttg = f"{s['time_to_goal_s']:.1f} s" if self.reached else "never"
        return (
            f"{s['scenario']:<8} {s['barrier']:<12} outcome={s['outcome']:<9} time_to_goal={ttg:<7} "
            f"min_clearance={s['min_clearance_m']:+.3f} m  max_slack={s['max_slack']:.3g}  "
            f"solve mean={s['solve_mean_us']:.1f} us p99={s['solve_p99_us']:.1f} us"
        )

    def to_json(self) -> str:
        """The summary as JSON."""
        return json.dumps(self.summary())
