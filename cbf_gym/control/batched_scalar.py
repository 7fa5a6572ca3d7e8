"""The one-step filter of one world: the single env's fast path, on the compiled kernel at N = 1.

At N = 1 the numpy kernel pays for every call (~170 of them per step), which costs more than the math.
:class:`ScalarFilter` runs :func:`cbf_gym.control.compiled_filter.filter_kernel`'s loop on views of one
:class:`cbf_gym.SafetyState` (no batch is stacked): the barrier rows with their sampled-data tightening, the
already-safe shortcut and the exact 2-variable QP, the answers of
:class:`~cbf_gym.control.batched_filter.BatchedCBFQP` for that world. Infeasible QPs go to the batched
maximin fallback (N = 1, numpy; rare). The pure filter only (no CLF row).

Example:
    >>> import numpy as np
    >>> from cbf_gym.params import Params
    >>> from cbf_gym.safety_state import SafetyState
    >>> s = SafetyState(time=0.0, robot=np.zeros(3), goal=np.array([5.0, 4.0, 0.0]), robot_radius=0.25,
    ...                 lookahead=0.15, obstacle_positions=np.array([[1.0, 0.0]]),
    ...                 obstacle_velocities=np.zeros((1, 2)), obstacle_radii=np.array([0.4]),
    ...                 previous_action=np.zeros(2), walls=None, v_max=2.0, omega_max=1.5, dt=0.1)
    >>> f = ScalarFilter(Params())
    >>> out = f.solve(s, 2.0, 0.0)
    >>> out.ok, out.shortcut, out.u[0] < 2.0
    (True, False, True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cbf_gym.control.batched_fallback import FALLBACK_NAMES, batched_maximin
from cbf_gym.control.compiled_fallback import compiled_maximin
from cbf_gym.control.compiled_filter import _kernel, kernel_constants
from cbf_gym.core.batched import point_bounds
from cbf_gym.params import Params

__all__ = ["ScalarFilter", "ScalarResult"]

_NO_WALLS = np.zeros((1, 0, 2))
_NO_OFFSETS = np.zeros((1, 0))


@dataclass(frozen=True)
class ScalarResult:
    """One world's filter step.

    Attributes:
        u: Executed physical input (v [m/s], ω [rad/s]).
        ok: The QP was solved (its answer executed).
        shortcut: The proposal satisfied every row and was executed without a solve.
        active: Indices of the active barrier rows (obstacles, then walls), as ``QPResult.active``.
        min_h: Smallest barrier value [m² obstacles, m walls] (+inf without rows).
        fallback: ``""``, ``"maximin"`` or ``"brake"``.
        rows: The normalised barrier rows ``(â (1, R, 2), b̂ (1, R))`` (obstacles, then walls) the QP was solved
            with, for the horizon layer's guard.
    """

    u: tuple[float, float]
    ok: bool
    shortcut: bool
    active: tuple[int, ...]
    min_h: float
    fallback: str
    rows: tuple[Any, Any]


class ScalarFilter:
    """The one-step safety filter of one world (see the module docstring).

    Args:
        params: Robot bounds, controller weights and gains, dt.
        barrier: ``"rear_axle"`` or ``"traditional"``.
        margin: Extra clearance on every safe radius and on the robot radius for walls [m].
        sampled_data: Tighten every row for the held control.
        on_infeasible: ``"fallback"``, ``"brake"`` or ``"none"`` (NaN input left for the caller).
        compiled_fallback: Run the maximin fallback compiled too (as ``BatchedCBFQP``; default); ``False``: the
            numpy ``batched_maximin`` (the reference).
    """

    def __init__(self, params: Params | None = None, *, barrier: str = "rear_axle", margin: float = 0.0,
                 sampled_data: bool = True, on_infeasible: str = "fallback", compiled_fallback: bool = True) -> None:
        self.params = params if params is not None else Params()
        if not isinstance(self.params, Params):
            raise TypeError(f"params must be a cbf_gym.Params, got {type(self.params).__name__}")
        if barrier not in ("rear_axle", "traditional"):
            raise ValueError(f"barrier must be 'rear_axle' or 'traditional', got {barrier!r}")
        if not math.isfinite(margin) or margin < 0:
            raise ValueError(f"margin must be finite and >= 0, got {margin!r}")
        if on_infeasible not in ("fallback", "brake", "none"):
            raise ValueError(f"on_infeasible must be 'fallback', 'brake' or 'none', got {on_infeasible!r}")
        r, c = self.params.robot, self.params.controller
        self.lookahead = r.lookahead if barrier == "rear_axle" else 0.0
        self.v_max, self.w_max = r.v_max, r.omega_max
        self.on_infeasible = on_infeasible
        speed, accel = point_bounds(self.lookahead, r.v_max, r.omega_max)
        self._params, self._metric = kernel_constants(self.lookahead, r.radius + float(margin), speed, accel,
                                                      self.params.sim.dt, c.alpha, bool(sampled_data), r.v_max,
                                                      r.omega_max, c.Q)
        self._hi = np.array([r.v_max, r.omega_max])
        self.compiled_fallback = bool(compiled_fallback)

    def solve(self, s: Any, v: float, w: float) -> ScalarResult:
        """Filter the physical proposal (v [m/s], ω [rad/s]) (inside the box) against world ``s``.

        Args:
            s: A :class:`cbf_gym.SafetyState` (float64 arrays, as the env hands them out).
            v: Proposed speed [m/s].
            w: Proposed turn rate [rad/s].

        Returns:
            The :class:`ScalarResult`.
        """
        m = s.obstacle_radii.shape[0]
        if s.walls is None:
            normals, offsets = _NO_WALLS, _NO_OFFSETS
        else:
            normals, offsets = s.walls.normals[None], s.walls.offsets[None]
        nr = m + offsets.shape[1]
        u = np.empty((1, 2))
        ok = np.empty(1, dtype=np.bool_)
        shortcut = np.empty(1, dtype=np.bool_)
        active = np.empty((1, nr), dtype=np.bool_)
        min_h = np.empty(1)
        a_hat = np.empty((1, nr, 2))
        b_hat = np.empty((1, nr))
        used = np.empty((1, nr), dtype=np.bool_)
        obstacle = np.ones((1, m), dtype=np.bool_)
        _kernel(s.robot[None], s.obstacle_positions[None], s.obstacle_velocities[None], s.obstacle_radii[None],
                obstacle, normals, offsets, np.ones((1, nr - m), dtype=np.bool_), np.array([[v, w]], dtype=np.float64),
                self._params, self._metric, u, ok, shortcut, active, min_h, a_hat, b_hat, used)
        h = float(min_h[0])
        if ok[0]:
            act = () if shortcut[0] else tuple(np.flatnonzero(active[0]).tolist())
            return ScalarResult((float(u[0, 0]), float(u[0, 1])), True, bool(shortcut[0]), act, h, "", (a_hat, b_hat))
        if self.on_infeasible == "none":
            return ScalarResult((math.nan, math.nan), False, False, (), h, "", (a_hat, b_hat))
        if self.on_infeasible == "brake" or nr == 0:
            return ScalarResult((0.0, 0.0), False, False, (), h, "brake", (a_hat, b_hat))
        if self.compiled_fallback:
            kind = np.zeros(1, dtype=np.intp)
            compiled_maximin(np.zeros(1, dtype=np.intp), a_hat, b_hat, obstacle, np.ones((1, nr - m), dtype=np.bool_),
                             self._params, u, kind)
            ub = u
        else:
            rows = np.zeros((1, nr), dtype=bool)
            rows[0, :m] = True
            ub, kind = batched_maximin(a_hat, b_hat, rows, ~rows, -self._hi, self._hi)
        return ScalarResult((float(ub[0, 0]), float(ub[0, 1])), False, False, (), h, str(FALLBACK_NAMES[kind[0]]),
                            (a_hat, b_hat))
