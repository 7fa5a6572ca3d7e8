"""The horizon-aware safety layer (gatekeeper / backup-CBF family) over the one-step QP, for one world.

The layer keeps a *verified plan*: a sequence of inputs that stays at least ``clearance_margin`` clear of
every predicted obstacle and wall for T seconds (:mod:`cbf_gym.control.horizon`), and only ever executes
the first step of a verified plan. Each step (:meth:`HorizonLayer.decide`):

1. ``"qp"``: the one-step QP's answer, if that step followed by one of the K backup manoeuvres is verified
   (one vectorised pass over K backups × S steps × M obstacles);
2. ``"searched"``: else the verified candidate nearest the proposal (in the Q-norm) of a grid of first
   inputs led by the proposal itself, in three vectorised passes: the ``search_chunk`` nearest, each followed
   by the ``search_backups`` backups that came closest for the QP's answer; the rest of the grid with those;
   the ``search_chunk // 2`` nearest with all K backups; then, when the last verified plan has under
   ``hold_refresh`` left, the held search (each candidate held for each of ``hold_times``, then a grid input);
3. ``"backup"``: else the next step of the last verified plan, if it still verifies against the current
   prediction;
4. ``"none"``: else (no verified plan) the QP's answer when the QP was solved — the paper's one-step filter,
   exactly as with ``horizon=0`` — or, when it was infeasible, the input tried with the largest predicted
   clearance.

If every obstacle moves as predicted and a plan was verified at step t, the plan's remaining steps stay
verified, so the robot stays clear until at least t + T (Agrawal, Chen & Panagou, "gatekeeper"; Chen,
Jankovic, Santillo & Ames, backup CBFs, arXiv 2104.11332).

Example:
    >>> import numpy as np
    >>> from cbf_gym.params import Params
    >>> from cbf_gym.safety_state import SafetyState
    >>> s = SafetyState(time=0.0, robot=np.zeros(3), goal=np.array([5.0, 0.0, 0.0]), robot_radius=0.25,
    ...                 lookahead=0.15, obstacle_positions=np.array([[1.5, 0.0]]),
    ...                 obstacle_velocities=np.zeros((1, 2)), obstacle_radii=np.array([0.4]),
    ...                 previous_action=np.zeros(2), walls=None, v_max=2.0, omega_max=1.5, dt=0.1)
    >>> layer = HorizonLayer(Params())
    >>> u, kind, clearance = layer.decide(s, np.array([2.0, 0.0]), np.array([2.0, 0.0]))
    >>> kind  # full speed at a static obstacle 1.5 m ahead, then braking: still clear
    'qp'
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.params import Params
from oracles.horizon import (
    backup_library,
    body_centres,
    candidate_grid,
    plan_clearance,
    single_plan_clearance,
    track_clearance,
)
from oracles.predict import Predictor, ReflectingPredictor

__all__ = ["PLAN_KINDS", "HorizonLayer"]

PLAN_KINDS = ("qp", "searched", "backup", "none")
_EMPTY_WALLS = (np.zeros((1, 0, 2)), np.zeros((1, 0)), np.zeros((1, 0), dtype=bool))


class HorizonLayer:
    """Verify the QP's answer over a horizon; search or fall back on the last verified plan if it fails.

    Args:
        params: All parameters; ``params.horizon`` sets T, the backups and the search grid.
        predictor: Obstacle predictor (default :class:`~cbf_gym.control.predict.ReflectingPredictor`).

    Raises:
        ValueError: ``params.horizon.horizon`` shorter than two control steps.
    """

    def __init__(self, params: Params, predictor: Predictor | None = None) -> None:
        hp, r, dt = params.horizon, params.robot, params.sim.dt
        self.params = params
        self.steps = hp.steps(dt)
        if self.steps < 2:
            raise ValueError(f"HorizonParams.horizon must be at least two steps (2·dt = {2 * dt:g} s), "
                             f"got {hp.horizon!r}")
        if predictor is not None and not isinstance(predictor, Predictor):
            raise TypeError(f"predictor must have reset() and track(state, steps), got {type(predictor).__name__}")
        self.predictor: Predictor = predictor if predictor is not None else ReflectingPredictor(hp.match_tolerance)
        self.dt, self.margin = dt, hp.clearance_margin
        self.lookahead, self.radius = r.lookahead, r.radius
        self.backups, self.backup_names = backup_library(hp, r.v_max, r.omega_max, dt, self.steps - 1)
        self._bq, self._bdev = body_centres(self.backups, dt, r.lookahead)
        self._grid = candidate_grid(hp, r.v_max, r.omega_max)
        self._chunk = hp.search_chunk
        self._search_backups = hp.search_backups
        self._q = np.asarray(params.controller.Q)
        self._holds = hp.hold_steps(dt)
        self._refresh = round(hp.hold_refresh / dt)
        self._tails = candidate_grid(hp, r.v_max, r.omega_max, hp.hold_tails)
        self.reset()

    def reset(self) -> None:
        """Forget the plan and the predictor's cache (a new episode)."""
        self.predictor.reset()
        self.plan: NDArray[np.float64] | None = None  # remaining inputs of the last verified plan (R, 2)
        self.track: NDArray[np.complex128] | None = None
        self._sticky = 0  # the backup that verified last

    def _world(self, s: Any) -> tuple[Any, ...]:
        n = s.n_obstacles
        radii = np.asarray(s.obstacle_radii, dtype=np.float64)[None]
        mask = np.ones((1, n), dtype=bool)
        if s.walls is None or not len(s.walls):
            normals, offsets, wmask = _EMPTY_WALLS
        else:
            normals, offsets = s.walls.normals[None], s.walls.offsets[None]
            wmask = np.ones(offsets.shape, dtype=bool)
        return radii, mask, normals, offsets, wmask

    def _clearance(self, pose: NDArray[np.float64], first: NDArray[np.float64], world: tuple[Any, ...],
                   track: NDArray[np.complex128]) -> NDArray[np.float64]:
        """(C, K) clearances of ``first`` (C, 2) followed by each backup."""
        return plan_clearance(pose[None], first[None], self._bq, self._bdev, track[None], *world, self.dt,
                              self.lookahead, self.radius)[0]

    def _remaining_clearance(self, pose: NDArray[np.float64], plan: NDArray[np.float64], world: tuple[Any, ...],
                             track: NDArray[np.complex128]) -> float:
        q, dev = body_centres(plan[None], self.dt, self.lookahead)
        centres = pose[0] + 1j * pose[1] + np.exp(1j * pose[2]) * q
        n = plan.shape[0]
        return float(track_clearance(centres[None], dev[None], track[None, : n + 1], *world, self.radius)[0, 0])

    def _stopped_clearance(self, pose: NDArray[np.float64], world: tuple[Any, ...],
                           track: NDArray[np.complex128]) -> float:
        """Clearance of the rest of the last verified plan, then standing still to the horizon's end [m]."""
        assert self.plan is not None
        still = np.zeros((self.steps - self.plan.shape[0], 2))
        return self._remaining_clearance(pose, np.concatenate((self.plan, still)), world, track)

    def _adopt(self, first: NDArray[np.float64], k: int) -> NDArray[np.float64]:
        self.plan = self.backups[k]
        self._sticky = k
        return first

    def decide(self, s: Any, proposed: NDArray[np.float64], answer: NDArray[np.float64],
               qp_solved: bool = True) -> tuple[NDArray[np.float64], str, float]:
        """Choose the input to execute now.

        Args:
            s: The world's :class:`~cbf_gym.SafetyState`.
            proposed: The policy's proposal, physical (v [m/s], ω [rad/s]).
            answer: The one-step QP's answer (or its fallback), physical.
            qp_solved: ``answer`` solves the QP (``False``: it is the infeasible QP's fallback). With no
                verified plan, a solved QP's answer is executed (the one-step filter's own guarantee).

        Returns:
            ``(input, plan kind, predicted clearance of the executed plan [m])``; the kind is one of
            :data:`PLAN_KINDS`.
        """
        track = self.predictor.track(s, self.steps)
        self.track = track
        pose = np.asarray(s.robot, dtype=np.float64)
        world = self._world(s)
        # 1. The QP's answer: the backup that verified last time first (one plan), then all K.
        sticky = self._sticky
        reach = world[0][0] + self.radius
        walls = (world[2][0], world[3][0])
        c1 = single_plan_clearance(pose, answer, self._bq[sticky], self._bdev[sticky], track, reach, *walls,
                                   self.dt, self.lookahead, self.radius)
        if c1 >= self.margin:
            return self._adopt(answer, sticky), "qp", float(c1)
        clear = self._clearance(pose, answer[None], world, track)[0]
        k = int(clear.argmax())
        if clear[k] >= self.margin:
            return self._adopt(answer, k), "qp", float(clear[k])
        # 2. Search: the proposal first, then the grid nearest the proposal in the Q-norm, each followed by
        # the backups that came closest for the QP's answer.
        top = np.argsort(-clear, kind="stable")[: self._search_backups]
        cands = np.concatenate((proposed[None], self._grid))
        diff = cands - proposed
        order = np.argsort(np.einsum("ci,ij,cj->c", diff, self._q, diff), kind="stable")
        cands = cands[order]
        best_u, best_c, best_k = answer, float(clear[k]), k
        # Three passes, each one vectorised call: the nearest candidates with the closest backups, then the
        # rest of the grid with them, then the nearest candidates with every backup.
        n_near = self._chunk
        every = np.arange(len(self.backups))
        for chunk, backups in ((cands[:n_near], top), (cands[n_near:], top), (cands[: max(1, n_near // 2)], every)):
            if not chunk.shape[0]:
                continue
            cc = plan_clearance(pose[None], chunk[None], self._bq[backups], self._bdev[backups], track[None], *world,
                                self.dt, self.lookahead, self.radius)[0]  # (chunk, backups)
            per = cc.max(axis=1)
            ok = np.flatnonzero(per >= self.margin)
            if ok.size:
                i = int(ok[0])
                return self._adopt(chunk[i], int(backups[cc[i].argmax()])), "searched", float(per[i])
            i = int(per.argmax())
            if per[i] > best_c:
                best_u, best_c, best_k = chunk[i], float(per[i]), int(backups[cc[i].argmax()])
        # 2b. The held search, when the last verified plan is short or gone, or when stopping where it ends would not
        # stay clear to the horizon's end: each candidate (nearest first) held for each hold length, then each grid
        # input held to the end; the first that verifies.
        left = 0 if self.plan is None else self.plan.shape[0]
        stopped = left and self._stopped_clearance(pose, world, track) < self.margin  # (only with a plan left)
        if self._holds and (left < self._refresh or stopped):
            for c in cands:
                for h in self._holds:
                    for g in self._tails:  # the second segment: a tail-grid input held to the horizon's end
                        seq = np.concatenate((np.repeat(c[None], h, axis=0), np.repeat(g[None], self.steps - h, 0)))
                        clr = self._remaining_clearance(pose, seq, world, track)
                        if clr >= self.margin:
                            self.plan = seq[1:]
                            return c.copy(), "searched", clr
        # 3. The last verified plan, if it still verifies.
        c_plan = -np.inf
        if self.plan is not None and self.plan.shape[0]:
            c_plan = self._remaining_clearance(pose, self.plan, world, track)
            if c_plan >= self.margin:
                u = self.plan[0]
                self.plan = self.plan[1:]
                return u.copy(), "backup", c_plan
        # 4. No verified plan: the QP's answer if it solved the QP (the one-step filter, as with horizon=0),
        # else whichever tried input (the rest of the last plan included) has the largest predicted clearance.
        if qp_solved:
            self._adopt(answer, k)
            return answer, "none", float(clear[k])
        if self.plan is not None and self.plan.shape[0] and c_plan > best_c:
            u = self.plan[0]
            self.plan = self.plan[1:]
            return u.copy(), "none", c_plan
        u = np.asarray(best_u, dtype=np.float64)
        self._adopt(u, best_k)
        return u.copy(), "none", best_c
