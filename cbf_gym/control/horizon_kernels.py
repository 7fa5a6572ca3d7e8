"""The horizon layer's kernels, compiled (numba) over N worlds: prediction, verification, search, backup.

One implementation of each formula (the numpy versions are the tests' oracles, ``tests/oracles/``):

* **prediction** (:func:`predict_world`): the env's sampled-motion rule — one velocity held over each step,
  events (a wall, the end of a ping-pong or stopping segment) landing exactly on step ends — from each obstacle's
  position, the velocity it holds over the coming step and its motion hints (nominal speed, the box its centre
  stays in, what it does on the box's boundary). Without hints, or for a motion no rule covers (NaN speed): the
  reported velocity, reflected by the walls.
* **verification** (:func:`plan_clearance`): a lower bound on the clearance of a plan (a first input held one
  step, then a backup manoeuvre): per step the exact closest approach of the chord between the relative
  positions at the step's ends, less the arc's largest deviation from its chord, L·|ω·dt|/8; walls are linear
  in the centre, so their minimum over a chord is at an end. With a ``cutoff`` the scan stops as soon as the
  running minimum falls below it (the result is then a bound that is already below the cutoff).
* **the decision** (:func:`decide_kernel`): per world (1) the QP's answer followed by the backup that verified
  last, else by any of the K backups; (2) else a search over a grid of first inputs led by the proposal, nearest
  the proposal in the Q-norm first, in three passes (the ``search_chunk`` nearest with the ``search_backups``
  backups that came closest for the QP's answer; the rest of the grid with those; the ``search_chunk // 2``
  nearest with every backup); (2b) when the last verified plan has under ``hold_refresh`` left (or there is
  none), or when standing still where it ends would not stay clear to the horizon's end (a plan verified only over
  what is left of it can leave the robot stopped where an obstacle will arrive), the *held search*: each
  candidate, nearest first, held for each of ``hold_times``, then each grid input held to the horizon's end
  (escapes that need the first input kept a while, then another: the escape oracle's two-segment plans, which the
  one-step-then-backup search cannot find);
  (3) else the next step of the last verified plan, if it still verifies; (4) else
  the QP's answer when it was solved (the paper's one-step filter), or the tried input with the largest
  predicted clearance.

**Obstacles the prediction cannot reproduce** (``guard`` rows: a NaN speed hint, i.e. waypoint loops, multi-point
paths and user-defined models): whenever the one-step QP is feasible, every input the layer executes also satisfies
those obstacles' one-step barrier rows (the rows the QP was solved with). A searched input or a backup step that
violates one is not taken; the QP's answer always satisfies them. So for such an obstacle the executed input lies in
the paper's filter's safe set whenever that set is not empty, whatever the prediction said.

The body-frame trick: the unicycle is SE(2)-equivariant, so a fixed input sequence driven from pose (p, θ) has its
centres at ``p + e^{iθ}·q``, ``q`` the centres from the origin, computed once per backup (:func:`body_centres`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

from cbf_gym.control.plan_geometry import held_prefix_clearance, hold_clearance, plan_clearance, remaining_clearance
from cbf_gym.control.predict import predict_world

__all__ = [
    "KIND_BACKUP",
    "KIND_NONE",
    "KIND_QP",
    "KIND_SEARCHED",
    "PLAN_KINDS",
    "decide_kernel",
]

PLAN_KINDS = ("qp", "searched", "backup", "none")
KIND_QP, KIND_SEARCHED, KIND_BACKUP, KIND_NONE = 0, 1, 2, 3
GUARD_TOL = 1e-7  # [row units] a guarded row counts as satisfied down to this (the QP's answers hold it to ~1e-9)

F64 = NDArray[np.float64]
C128 = NDArray[np.complex128]


# ---------------------------------------------------------------------------------------------- the decision
@njit(cache=True, nogil=True, error_model="numpy")
def _guarded(a_hat: F64, b_hat: F64, guard: NDArray[np.bool_], v: float, w: float) -> bool:
    """Whether (v, ω) satisfies every guarded one-step barrier row ``â·u ≥ b̂`` (to :data:`GUARD_TOL`)."""
    for r in range(b_hat.shape[0]):
        if guard[r] and a_hat[r, 0] * v + a_hat[r, 1] * w - b_hat[r] < -GUARD_TOL:
            return False
    return True


@njit(cache=True, nogil=True, error_model="numpy")
def _stable_order(keys: F64, out: NDArray[np.int64]) -> None:
    """Indices sorting ``keys`` ascending, ties in index order (insertion sort: the arrays are short)."""
    n = keys.shape[0]
    for i in range(n):
        out[i] = i
    for i in range(1, n):
        j = i
        idx = out[i]
        while j > 0 and keys[out[j - 1]] > keys[idx]:
            out[j] = out[j - 1]
            j -= 1
        out[j] = idx


@njit(cache=True, nogil=True, error_model="numpy")
def _adopt(seq: F64, backup: F64, v: float, w: float, hold: int) -> None:
    """A plan's inputs after its first: ``(v, ω)`` for ``hold`` − 1 more steps, then the backup's first ones."""
    n = seq.shape[0]
    for i in range(n):
        if i < hold - 1:
            seq[i, 0], seq[i, 1] = v, w
        else:
            seq[i, 0], seq[i, 1] = backup[i - hold + 1, 0], backup[i - hold + 1, 1]


@njit(cache=True, nogil=True, error_model="numpy")
def decide_kernel(consts: NDArray[np.void], pose: F64, proposed: F64, answer: F64, solved: NDArray[np.bool_],
                  live: NDArray[np.bool_], positions: F64, velocities: F64, radii: F64, omask: NDArray[np.bool_],
                  speeds: F64, boxes: F64, rebound: NDArray[np.int8], normals: F64, offsets: F64,
                  wmask: NDArray[np.bool_], predict: bool, track: C128, a_hat: F64, b_hat: F64,
                  guard: NDArray[np.bool_], guard_unpredicted: bool, backups: F64, bq: C128, bdev: F64, grid: F64,
                  holds: NDArray[np.int64],
                  tails: F64, tq: C128, tdev: F64, Q: F64, plan_k: NDArray[np.int64], plan_pos: NDArray[np.int64],
                  plan_seq: F64, sticky: NDArray[np.int64],
                  cache_v: C128, cache_vn: C128, cache_speed: F64, cache_ok: NDArray[np.bool_], out_u: F64,
                  out_kind: NDArray[np.int8], out_clear: F64) -> None:
    """The layer's step for N worlds (see the module docstring); state and outputs are written in place.

    Args:
        consts: The layer's :data:`~cbf_gym.control.kernel_consts.LAYER_CONSTS` record.
        pose: Rear-axle poses (N, 3) [m, m, rad].
        proposed: The policies' proposals (N, 2) [m/s, rad/s].
        answer: Written: the one-step QP's answers, or their fallbacks (as ``out_u`` holds them on entry) (N, 2).
        solved: The QP was solved (N,).
        live: Worlds to decide (N,); the others are left as they are.
        positions: Obstacle centres (N, M, 2) [m].
        velocities: Obstacle velocities held over the coming step (N, M, 2) [m/s].
        radii: Obstacle radii (N, M) [m].
        omask: Real obstacle columns (N, M).
        speeds: Nominal-speed hints (N, M) [m/s] (NaN: unknown).
        boxes: Centre-box hints (N, M, 4) [m] (NaN rows: unknown).
        rebound: Rebound hints (N, M).
        normals: Wall normals (N, W, 2).
        offsets: Wall offsets (N, W) [m].
        wmask: Real wall rows (N, W).
        predict: Predict the tracks here (``False``: ``track`` holds a caller's prediction).
        track: Obstacle centres at the S + 1 step ends (N, S + 1, M) [m]; written when ``predict``.
        a_hat: The one-step QP's normalised rows (N, R, 2), obstacles then walls.
        b_hat: Their right-hand sides (N, R).
        guard: Written: rows every executed input must satisfy when the QP was solved (N, R).
        guard_unpredicted: Guard the rows of obstacles the prediction cannot reproduce (NaN ``speeds``).
        backups: Backup input sequences (K, S − 1, 2).
        bq: Their body-frame centres (K, S) (:func:`body_centres`).
        bdev: Their deviations (K, S − 1) [m].
        grid: Candidate first inputs of the search (G, 2).
        holds: Hold lengths of the held search [steps] (H,), ascending (empty: none).
        tails: The held search's second segments (T, S − 1, 2): each grid input held to the horizon's end.
        tq: Their body-frame centres (T, S).
        tdev: Their deviations (T, S − 1) [m].
        Q: Tracking weight (2, 2) of the search's nearness.
        plan_k: Backup index of each world's verified plan, −1 for none (N,); updated.
        plan_pos: Next step of that plan (N,); updated.
        plan_seq: The inputs of that plan after its first (N, S − 1, 2); updated.
        sticky: The backup that verified last (N,); updated.
        cache_v: The prediction's velocities held over the step after the track's last end (N, M) [m/s] (its
            cache, with ``track``).
        cache_vn: Its nominal velocities after the track's last step (N, M) [m/s].
        cache_speed: Its nominal speeds (N, M) [m/s].
        cache_ok: Whether each world's cache holds the previous step's prediction (N,); updated.
        out_u: On entry the one-step answers (N, 2); the executed inputs on return.
        out_kind: :data:`KIND_QP`, :data:`KIND_SEARCHED`, :data:`KIND_BACKUP` or :data:`KIND_NONE` (N,).
        out_clear: Predicted clearance of the executed plan (N,) [m].
    """
    c = consts[0]
    n = pose.shape[0]
    nk = bq.shape[0]
    ng = grid.shape[0]
    dt, lk, rad, margin = c.dt, c.lookahead, c.radius, c.margin
    n_near = min(c.chunk, ng + 1)
    n_last = min(max(1, c.chunk // 2), ng + 1)
    n_top = min(c.search_backups, nk)
    clear = np.empty(nk)
    neg = np.empty(nk)
    top = np.empty(nk, dtype=np.int64)
    best_top = np.empty(max(n_top, 1))
    every = np.arange(nk)
    cands = np.empty((ng + 1, 2))
    dist = np.empty(ng + 1)
    order = np.empty(ng + 1, dtype=np.int64)
    reach = np.empty(radii.shape[1])
    m = radii.shape[1]
    one = np.int64(1)  # a typed 1, so _adopt compiles once (a literal 1 would type it a second time)
    for e in range(n):
        answer[e, 0], answer[e, 1] = out_u[e, 0], out_u[e, 1]
        out_kind[e] = KIND_NONE
        out_clear[e] = math.nan
        for j in range(guard.shape[1]):
            guard[e, j] = guard_unpredicted and j < m and omask[e, j] and math.isnan(speeds[e, j])
        if not live[e]:
            continue
        tr = track[e]
        if predict:
            predict_world(positions[e], velocities[e], radii[e], omask[e], speeds[e], boxes[e], rebound[e],
                          normals[e], offsets[e], wmask[e], dt, tr, cache_v[e], cache_vn[e], cache_speed[e],
                          cache_ok[e], c.tolerance)
            cache_ok[e] = True
        for j in range(reach.shape[0]):
            reach[j] = radii[e, j] + rad
        om, nw, of, wm = omask[e], normals[e], offsets[e], wmask[e]
        x, y, th = pose[e, 0], pose[e, 1], pose[e, 2]
        av, aw = answer[e, 0], answer[e, 1]
        # 1. the QP's answer followed by the backup that verified last, then by each of the K
        k0 = sticky[e]
        c1 = plan_clearance(x, y, th, av, aw, bq[k0], bdev[k0], tr, reach, om, nw, of, wm, dt, lk, rad, -math.inf)
        if c1 >= margin:
            out_u[e, 0], out_u[e, 1] = av, aw
            out_kind[e], out_clear[e] = KIND_QP, c1
            plan_k[e], plan_pos[e] = k0, 0
            _adopt(plan_seq[e], backups[k0], av, aw, one)
            continue
        # exact only where it can matter: the best, and the n_top best that rank the search's backups; a scan that
        # falls below the n_top-th best so far stops there (its value, still below that, is never used)
        kb = 0
        best_top[:] = -math.inf
        for k in range(nk):
            cut = best_top[n_top - 1] if k >= n_top else -math.inf
            ck = plan_clearance(x, y, th, av, aw, bq[k], bdev[k], tr, reach, om, nw, of, wm, dt, lk, rad, cut)
            clear[k] = ck
            if ck > clear[kb]:
                kb = k
            if ck >= cut:  # exact: into the n_top best so far (descending)
                i = min(k, n_top - 1)
                while i > 0 and best_top[i - 1] < ck:
                    best_top[i] = best_top[i - 1]
                    i -= 1
                best_top[i] = ck
        if clear[kb] >= margin:
            out_u[e, 0], out_u[e, 1] = av, aw
            out_kind[e], out_clear[e] = KIND_QP, clear[kb]
            plan_k[e], plan_pos[e], sticky[e] = kb, 0, kb
            _adopt(plan_seq[e], backups[kb], av, aw, one)
            continue
        # 2. the search: the proposal, then the grid, nearest the proposal first
        for k in range(nk):
            neg[k] = -clear[k]
        _stable_order(neg, top)
        pv, pw = proposed[e, 0], proposed[e, 1]
        cands[0, 0], cands[0, 1] = pv, pw
        for i in range(ng):
            cands[i + 1, 0], cands[i + 1, 1] = grid[i, 0], grid[i, 1]
        for i in range(ng + 1):
            d0, d1 = cands[i, 0] - pv, cands[i, 1] - pw
            dist[i] = d0 * Q[0, 0] * d0 + d0 * Q[0, 1] * d1 + d1 * Q[1, 0] * d0 + d1 * Q[1, 1] * d1
        _stable_order(dist, order)
        guarded = solved[e]
        best_v, best_w, best_c, best_k = av, aw, clear[kb], kb
        found = False
        for phase in range(3):
            lo, hi = (0, n_near) if phase == 0 else ((n_near, ng + 1) if phase == 1 else (0, n_last))
            ks = top[:n_top] if phase < 2 else every
            for i in range(lo, hi):
                cv, cw = cands[order[i], 0], cands[order[i], 1]
                if guarded and not _guarded(a_hat[e], b_hat[e], guard[e], cv, cw):
                    continue
                cmax, kmax = -math.inf, -1
                for kk in ks:
                    # a solved QP's answer is the fallback, so only "verified or not" matters there
                    cut = max(margin if guarded else best_c, cmax)
                    cc = plan_clearance(x, y, th, cv, cw, bq[kk], bdev[kk], tr, reach, om, nw, of, wm, dt, lk, rad,
                                        cut)
                    if cc > cmax:
                        cmax, kmax = cc, kk
                if cmax >= margin:
                    out_u[e, 0], out_u[e, 1] = cv, cw
                    out_kind[e], out_clear[e] = KIND_SEARCHED, cmax
                    plan_k[e], plan_pos[e], sticky[e] = kmax, 0, kmax
                    _adopt(plan_seq[e], backups[kmax], cv, cw, one)
                    found = True
                    break
                if not guarded and cmax > best_c:
                    best_v, best_w, best_c, best_k = cv, cw, cmax, kmax
            if found:
                break
        if found:
            continue
        # 2b. the held search, when the last verified plan is short or gone, or when stopping where it ends would
        # not stay clear to the horizon's end (the plan would leave the robot where nothing can save it)
        pk, pp = plan_k[e], plan_pos[e]
        has_plan = pk >= 0 and pp < plan_seq.shape[1]
        left = plan_seq.shape[1] - pp if pk >= 0 else 0
        c_plan, c_stopped = -math.inf, math.inf
        stop_checked = holds.shape[0] > 0 and has_plan and left >= c.refresh
        if stop_checked:  # (the rest's own bound comes with it, for step 3)
            c_plan, c_stopped = remaining_clearance(x, y, th, plan_seq[e], pp, tr, reach, om, nw, of, wm, dt, lk, rad,
                                                    True)
        if holds.shape[0] and (left < c.refresh or c_stopped < margin):
            for i in range(ng + 1):
                cv, cw = cands[order[i], 0], cands[order[i], 1]
                if guarded and not _guarded(a_hat[e], b_hat[e], guard[e], cv, cw):
                    continue
                for h in holds:  # (ascending)
                    if held_prefix_clearance(x, y, th, cv, cw, h, tq[0], tdev[0], tr, reach, om, nw, of, wm, dt, lk,
                                             rad, margin, h) < margin:
                        break  # the input held h steps fails already: so does every tail after it, every longer hold
                    for kk in range(tq.shape[0]):
                        cc = hold_clearance(x, y, th, cv, cw, h, tq[kk], tdev[kk], tr, reach, om, nw, of, wm, dt,
                                            lk, rad, margin)
                        if cc >= margin:
                            out_u[e, 0], out_u[e, 1] = cv, cw
                            out_kind[e], out_clear[e] = KIND_SEARCHED, cc
                            plan_k[e], plan_pos[e] = sticky[e], 0
                            _adopt(plan_seq[e], tails[kk], cv, cw, h)
                            found = True
                            break
                    if found:
                        break
                if found:
                    break
            if found:
                continue
        # 3. the rest of the last verified plan, if it still verifies
        if has_plan:
            if not stop_checked:
                c_plan, _ = remaining_clearance(x, y, th, plan_seq[e], pp, tr, reach, om, nw, of, wm, dt, lk, rad,
                                                False)
            uv, uw = plan_seq[e, pp, 0], plan_seq[e, pp, 1]
            if c_plan >= margin and (not guarded or _guarded(a_hat[e], b_hat[e], guard[e], uv, uw)):
                out_u[e, 0], out_u[e, 1] = uv, uw
                out_kind[e], out_clear[e] = KIND_BACKUP, c_plan
                plan_pos[e] = pp + 1
                continue
        # 4. no verified plan: the solved QP's answer (the one-step filter), else the best tried input
        out_kind[e] = KIND_NONE
        if guarded:
            out_u[e, 0], out_u[e, 1] = av, aw
            out_clear[e] = clear[kb]
            plan_k[e], plan_pos[e], sticky[e] = kb, 0, kb
            _adopt(plan_seq[e], backups[kb], av, aw, one)
        elif has_plan and c_plan > best_c:
            out_u[e, 0], out_u[e, 1] = plan_seq[e, pp, 0], plan_seq[e, pp, 1]
            out_clear[e] = c_plan
            plan_pos[e] = pp + 1
        else:
            out_u[e, 0], out_u[e, 1] = best_v, best_w
            out_clear[e] = best_c
            plan_k[e], plan_pos[e], sticky[e] = best_k, 0, best_k
            _adopt(plan_seq[e], backups[best_k], best_v, best_w, one)
