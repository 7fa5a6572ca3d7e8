"""The horizon-aware safety layer (gatekeeper / backup-CBF family) over the one-step QP, for N worlds.

The layer keeps a *verified plan* per world: the executed step followed by one of K backup manoeuvres, at least
``clearance_margin`` clear of every predicted obstacle and wall for T seconds, and only ever executes the first
step of a verified plan. Each step (one compiled call for all worlds,
:func:`cbf_gym.control.horizon_kernels.decide_kernel`):

1. ``"qp"``: the one-step QP's answer, if that step followed by a backup is verified;
2. ``"searched"``: else the verified candidate nearest the proposal (in the Q-norm) of a grid of first inputs
   led by the proposal itself;
3. ``"backup"``: else the next step of the last verified plan, if it still verifies against the current
   prediction;
4. ``"none"``: else (no verified plan) the QP's answer when the QP was solved — the paper's one-step filter,
   exactly as with ``horizon=0`` — or, when it was infeasible, the input tried with the largest predicted
   clearance.

**What the guarantee covers.** If every obstacle moves as predicted and a plan was verified at step t, the plan's
remaining steps stay verified, so the robot stays clear until at least t + T (Agrawal, Chen & Panagou,
"gatekeeper"; Chen, Jankovic, Santillo & Ames, backup CBFs, arXiv 2104.11332). The default prediction is the env's
own sampled-motion rule: exact for static, constant-velocity, bouncing, two-point crossing (ping-pong) and
stopping-segment obstacles. For obstacles it cannot reproduce (waypoint loops, multi-point paths, user-defined
models: a NaN speed hint, or no hints at all) the layer keeps every executed input inside those obstacles'
one-step barrier rows whenever the QP is feasible (``HorizonParams.guard_unpredicted``), so for them it is held
to the paper's filter's safe set, whatever its prediction says.

A user predictor (:class:`~cbf_gym.control.predict.Predictor`, one per world) runs in Python and hands its tracks
to the same kernel: slower, documented.

This class holds the layer's constants (backups, grid, typed kernel parameters) and its per-world state (the
verified plans); :class:`~cbf_gym.control.engine.FilterEngine` runs it.

Example:
    >>> from cbf_gym.params import Params
    >>> layer = HorizonLayer(Params(), n_worlds=4)
    >>> layer.steps, layer.backups.shape, layer.plan(0).shape  # T = 3 s of 0.1 s steps, K backups, no plan yet
    (30, (31, 29, 2), (0, 2))
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.horizon_kernels import PLAN_KINDS
from cbf_gym.control.kernel_consts import layer_consts
from cbf_gym.control.plan_geometry import backup_library, body_centres, candidate_grid
from cbf_gym.control.predict import Predictor
from cbf_gym.params import Params

__all__ = ["PLAN_KINDS", "HorizonLayer"]

class HorizonLayer:
    """Verify the QP's answers over a horizon for N worlds; search or fall back on the last verified plans.

    Args:
        params: All parameters; ``params.horizon`` sets T, the backups and the search grid.
        n_worlds: N, the number of worlds decided together (1 for the single filter).
        predictor: A user obstacle predictor (deep-copied per world), run in Python; default ``None``: the
            env's sampled-motion rule, compiled.

    Raises:
        ValueError: ``params.horizon.horizon`` shorter than two control steps, or ``n_worlds`` < 1.
        TypeError: ``predictor`` without ``reset()`` and ``track(state, steps)``.
    """

    def __init__(self, params: Params, n_worlds: int = 1, predictor: Predictor | None = None) -> None:
        hp, r, dt = params.horizon, params.robot, params.sim.dt
        self.params = params
        self.steps = hp.steps(dt)
        if self.steps < 2:
            raise ValueError(f"HorizonParams.horizon must be at least two steps (2·dt = {2 * dt:g} s), "
                             f"got {hp.horizon!r}")
        if isinstance(n_worlds, bool) or not isinstance(n_worlds, (int, np.integer)) or n_worlds < 1:
            raise ValueError(f"n_worlds must be an integer >= 1, got {n_worlds!r}")
        if predictor is not None and not isinstance(predictor, Predictor):
            raise TypeError(f"predictor must have reset() and track(state, steps), got {type(predictor).__name__}")
        self.n = int(n_worlds)
        self.predictors = None if predictor is None else [copy.deepcopy(predictor) for _ in range(self.n)]
        self.consts = layer_consts(params, self.steps)
        self.holds = np.array(hp.hold_steps(dt), dtype=np.int64)  # the held search's hold lengths [steps]
        self.guard_unpredicted = bool(hp.guard_unpredicted)
        self.backups, self.backup_names = backup_library(hp, r.v_max, r.omega_max, dt, self.steps - 1)

        self._bq, self._bdev = body_centres(self.backups, dt, r.lookahead)
        self._grid = candidate_grid(hp, r.v_max, r.omega_max)
        # the held search's second segments: each input of the hold_tails grid held to the horizon's end
        tail_inputs = candidate_grid(hp, r.v_max, r.omega_max, hp.hold_tails)
        self.tails = np.ascontiguousarray(np.repeat(tail_inputs[:, None, :], self.steps - 1, axis=1))
        self._tq, self._tdev = body_centres(self.tails, dt, r.lookahead)
        self._q = np.array(params.controller.Q, dtype=np.float64)  # writable: one kernel type for every engine
        self.plan_k = np.full(self.n, -1, dtype=np.int64)
        self.plan_pos = np.zeros(self.n, dtype=np.int64)
        self.plan_seq = np.zeros((self.n, self.steps - 1, 2))  # each plan's inputs after its first
        self.sticky = np.zeros(self.n, dtype=np.int64)
        self.cache_ok = np.zeros(self.n, dtype=np.bool_)  # each world's cached prediction is the last step's

    def reset(self, rows: NDArray[np.bool_] | Sequence[int] | None = None) -> None:
        """Forget the plans (and the user predictors' caches) of ``rows`` (default: every world)."""
        idx = np.arange(self.n) if rows is None else np.asarray(rows)
        if idx.dtype == np.bool_:
            idx = np.flatnonzero(idx)
        self.plan_k[idx] = -1
        self.plan_pos[idx] = 0
        self.sticky[idx] = 0
        self.cache_ok[idx] = False
        if self.predictors is not None:
            for i in idx.tolist():
                self.predictors[i].reset()

    def plan(self, i: int = 0) -> NDArray[np.float64]:
        """The remaining inputs of world ``i``'s verified plan (R, 2) [m/s, rad/s] (empty: none)."""
        k = int(self.plan_k[i])
        return np.zeros((0, 2)) if k < 0 else self.plan_seq[i, int(self.plan_pos[i]):].copy()

    def user_tracks(self, batch: Any, live: NDArray[np.bool_], states: Any, out: NDArray[np.complex128]) -> None:
        """Fill ``out`` (N, S + 1, M) with the user predictors' tracks of the live worlds (the Python path).

        Raises:
            ValueError: A predictor's track of the wrong shape.
        """
        assert self.predictors is not None
        for i in np.flatnonzero(live).tolist():
            mask = batch.obstacle_mask[i]
            t = np.asarray(self.predictors[i].track(states(i), self.steps))
            if t.shape != (self.steps + 1, int(mask.sum())):
                raise ValueError(f"predictor.track must return shape ({self.steps + 1}, n_obstacles), got {t.shape}")
            out[i] = batch.obstacle_positions[i, :, 0] + 1j * batch.obstacle_positions[i, :, 1]
            out[i][:, mask] = t
