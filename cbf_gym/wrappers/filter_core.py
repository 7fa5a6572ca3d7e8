"""What both filter faces share: argument checks, parameter resolution, the engine they build, solve-time stats.

:class:`~cbf_gym.wrappers.safety_filter.SafetyFilter` (one env, N = 1) and
:class:`~cbf_gym.wrappers.vector_filter.VectorSafetyFilter` (N worlds) resolve their keyword overrides into one
:class:`~cbf_gym.params.Params` and build one :class:`~cbf_gym.control.engine.FilterEngine` here, so a keyword means
the same in both and is validated once.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from cbf_gym.control.engine import FALLBACK_NAMES, FilterEngine
from cbf_gym.control.horizon_layer import HorizonLayer
from cbf_gym.control.predict import Predictor
from cbf_gym.params import Params

__all__ = ["EPISODE_KEYS", "ON_INFEASIBLE", "InfeasibleQPError", "SolveTimeStats", "build_engine",
           "check_filter_args", "filter_params", "sampled_data_drift"]

ON_INFEASIBLE = ("fallback", "brake", "raise")
_FALLBACK_NAMES = tuple(str(name) for name in FALLBACK_NAMES)
EPISODE_KEYS = (
    "filter_episode_interventions",
    "filter_episode_intervention_rate",
    "filter_episode_infeasible",
    "filter_episode_mean_correction",
    "filter_episode_unverified",
)


def sampled_data_drift(params: Params) -> float:
    """Largest second-order drift of the robot centre over one held-control step [m].

    The QP enforces the continuous-time CBF condition at the start of each step; holding u for Δt
    lets the centre deviate from its first-order prediction by up to ½·a·Δt², a = ω_max·√(v_max² + l²ω_max²)
    its acceleration bound (≈ 1.5 cm with the paper's values). A radius margin of that size covers one
    step but not a policy that keeps pushing, step after step (the barrier then settles ≈ a·Δt/(2α)
    inside it); the filter therefore tightens each CBF condition by a rate instead (see
    :meth:`cbf_gym.CLFCBFQP.tightening`), which keeps h ≥ 0 through every step.

    Args:
        params: Robot bounds and time step.

    Returns:
        The drift bound [m].
    """
    r, dt = params.robot, params.sim.dt
    return 0.5 * r.omega_max * math.hypot(r.v_max, r.lookahead * r.omega_max) * dt**2


class InfeasibleQPError(RuntimeError):
    """Raised with ``on_infeasible="raise"`` when the filter's QP has no solution."""


class SolveTimeStats:
    """Solve-time statistics of one filter (kept out of ``info`` so rollouts stay deterministic).

    Args:
        window: How many recent solve times the percentiles use.
    """

    def __init__(self, window: int = 100_000) -> None:
        self._times: deque[float] = deque(maxlen=window)
        self.count = 0

    def add(self, seconds: float) -> None:
        """Record one solve time [s]."""
        self._times.append(seconds)
        self.count += 1

    def reset(self) -> None:
        """Forget everything."""
        self._times.clear()
        self.count = 0

    @property
    def median_us(self) -> float:
        """Median solve time [µs] (NaN before the first solve)."""
        return float(np.median(self._times)) * 1e6 if self._times else float("nan")

    @property
    def p99_us(self) -> float:
        """99th-percentile solve time [µs] (NaN before the first solve)."""
        return float(np.percentile(self._times, 99)) * 1e6 if self._times else float("nan")

    def as_dict(self) -> dict[str, float]:
        """``{"count", "median_us", "p99_us"}``."""
        return {"count": float(self.count), "median_us": self.median_us, "p99_us": self.p99_us}


def check_filter_args(barrier: str, on_infeasible: str, intervention_penalty: float, margin: float) -> None:
    """Refuse a bad keyword of either face, naming it (``ValueError``)."""
    if barrier not in ("rear_axle", "traditional"):
        raise ValueError(f"barrier must be 'rear_axle' or 'traditional', got {barrier!r}")
    if on_infeasible not in ON_INFEASIBLE:
        raise ValueError(f"on_infeasible must be one of {ON_INFEASIBLE}, got {on_infeasible!r}")
    if not np.isfinite(intervention_penalty) or intervention_penalty < 0:
        raise ValueError(f"intervention_penalty must be finite and >= 0, got {intervention_penalty!r}")
    if not np.isfinite(margin) or margin < 0:
        raise ValueError(f"margin must be finite and >= 0, got {margin!r}")


def filter_params(base: Params | None, *, alpha: float | None = None, intervention_threshold: float | None = None,
                  horizon: float | None = None, backend: str | None = None) -> Params:
    """The filter's parameters: ``base`` (the env's, else the paper's) with the face's keyword overrides.

    Raises:
        TypeError: ``base`` is not a :class:`~cbf_gym.params.Params`, or ``horizon`` not a number of seconds.
        ValueError: An override out of its range (the dataclasses' own validation).
    """
    base = base or Params()
    if not isinstance(base, Params):
        raise TypeError(f"params must be a cbf_gym.Params, got {type(base).__name__}")
    controller = base.controller
    if alpha is not None:
        controller = controller.replace(alpha=alpha)
    if intervention_threshold is not None:
        controller = controller.replace(intervention_threshold=intervention_threshold)
    solver = base.solver if backend is None else base.solver.replace(backend=backend)
    hp = base.horizon
    if horizon is not None:
        if isinstance(horizon, bool) or not isinstance(horizon, (int, float, np.integer, np.floating)):
            raise TypeError(f"horizon must be a number of seconds, got {type(horizon).__name__}")
        hp = hp.replace(horizon=float(horizon))
    return Params(robot=base.robot, controller=controller, sim=base.sim, solver=solver, horizon=hp)


def build_engine(params: Params, n: int, *, barrier: str, margin: float, sampled_data: bool, on_infeasible: str,
                 predictor: Predictor | None, clf: bool = False) -> tuple[HorizonLayer | None, FilterEngine]:
    """The horizon layer (``None`` at T = 0) and the engine of N worlds for the resolved ``params``.

    With ``on_infeasible="raise"`` the engine leaves infeasible worlds unsolved (``"none"``) and the face raises;
    ``clf`` solves the paper's relaxed CLF row in the engine's exact QP.
    """
    layer = HorizonLayer(params, n, predictor) if params.horizon.steps(params.sim.dt) else None
    engine = FilterEngine(params, n, barrier=barrier, margin=margin, sampled_data=sampled_data,
                          on_infeasible="none" if on_infeasible == "raise" else on_infeasible, layer=layer, clf=clf)
    return layer, engine
