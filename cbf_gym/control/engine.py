"""The filter engine: one-step QP, fallback and horizon layer for N worlds, compiled (numba).

``SafetyFilter`` (N = 1) and ``VectorSafetyFilter`` (N worlds) are thin faces of :class:`FilterEngine`. Per step it
runs, for every live world, three compiled stages:

1. :func:`cbf_gym.control.compiled_filter.onestep_kernel`: the barrier rows of obstacles and walls with their
   sampled-data tightening and the exact QP (2 variables, 3 with the CLF row's slack; the already-safe shortcut
   first), or answers a caller solved elsewhere (daqp, OSQP: ``given``) for the *same* rows; braking where asked;
2. the maximin fallback of the worlds whose QP is infeasible (walls kept hard,
   :mod:`cbf_gym.control.compiled_fallback`), only when there are such worlds;
3. with a horizon layer, :func:`cbf_gym.control.horizon_kernels.decide_kernel`: guard rows, then verify, search
   or back up.

Each stage is compiled on first use, so a cold numba cache compiles only what a filter uses. Buffers are allocated
once per scene shape (N, M obstacles, W walls) and reused, so the N = 1 path allocates nothing N-shaped per step;
the results are views of those buffers, valid until the next step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cbf_gym.control.compiled_fallback import _maximin
from cbf_gym.control.compiled_filter import onestep_kernel
from cbf_gym.control.horizon_kernels import KIND_NONE, decide_kernel
from cbf_gym.control.horizon_layer import HorizonLayer
from cbf_gym.control.kernel_consts import filter_consts
from cbf_gym.params import Params

__all__ = ["FALLBACK_CODES", "FALLBACK_NAMES", "EngineResult", "FilterEngine", "OneWorld", "WorldsView", "one_world"]

FALLBACK_CODES = {"fallback": 0, "brake": 1, "none": 2}  # what an infeasible world executes
FALLBACK_NAMES = np.array(["", "maximin", "brake"])  # the info's name of each EngineResult.fallback code
F64 = NDArray[np.float64]
B = NDArray[np.bool_]


_NO_WALLS = (np.zeros((1, 0, 2)), np.zeros((1, 0)), np.zeros((1, 0), dtype=np.bool_))
_NO_GOAL = np.zeros((1, 3))  # read only with the CLF row, which needs a goal
_NO_GOAL.setflags(write=False)


class OneWorld:
    """One world as a batch of N = 1 for :meth:`FilterEngine.step`: views with a leading axis, no copies, no checks.

    Build it from a :class:`~cbf_gym.SafetyState` (:func:`one_world`) or, in an env, from its own arrays
    (:meth:`from_arrays`); the engine only reads it.
    """

    __slots__ = ("goal", "obstacle_boxes", "obstacle_mask", "obstacle_positions", "obstacle_radii",
                 "obstacle_rebound", "obstacle_speeds", "obstacle_velocities", "robot", "wall_mask", "wall_normals",
                 "wall_offsets")

    def __init__(self, robot: F64, positions: F64, velocities: F64, radii: F64, walls: Any,
                 speeds: F64 | None = None, boxes: F64 | None = None, rebound: NDArray[np.int8] | None = None,
                 goal: F64 | None = None) -> None:
        m = radii.shape[0]
        self.robot = robot[None]
        self.goal = _NO_GOAL if goal is None else goal[None]
        self.obstacle_positions = positions[None]
        self.obstacle_velocities = velocities[None]
        self.obstacle_radii = radii[None]
        mask = _MASKS.get(m)
        if mask is None:
            mask = _MASKS[m] = _frozen_ones(m)
        self.obstacle_mask = mask
        self.obstacle_speeds = None if speeds is None else speeds[None]
        self.obstacle_boxes = None if boxes is None else boxes[None]
        self.obstacle_rebound = None if rebound is None else rebound[None]
        if walls is None or not len(walls.offsets):
            self.wall_normals, self.wall_offsets, self.wall_mask = _NO_WALLS
        else:
            self.wall_normals, self.wall_offsets = walls.normals[None], walls.offsets[None]
            w = walls.offsets.shape[0]
            wmask = _MASKS.get(w)
            if wmask is None:
                wmask = _MASKS[w] = _frozen_ones(w)
            self.wall_mask = wmask


class WorldsView:
    """N worlds as :meth:`FilterEngine.step` reads them: read-only views of an env's live arrays, no copies.

    A vector env's :meth:`~cbf_gym.envs.vector.UnicycleNavVectorEnv.engine_view` (the fields of a
    :class:`~cbf_gym.SafetyBatch` that the engine reads, without the batch's copies); they follow the env's live
    arrays, so they read each step's numbers until a reset reallocates those arrays.
    """

    __slots__ = ("goal", "obstacle_boxes", "obstacle_mask", "obstacle_positions", "obstacle_radii",
                 "obstacle_rebound", "obstacle_speeds", "obstacle_velocities", "robot", "wall_mask", "wall_normals",
                 "wall_offsets")

    def __init__(self, robot: F64, goal: F64, positions: F64, velocities: F64, radii: F64, mask: B, normals: F64,
                 offsets: F64, wall_mask: B, speeds: F64, boxes: F64, rebound: NDArray[np.int8]) -> None:
        self.robot, self.goal, self.obstacle_positions, self.obstacle_velocities = robot, goal, positions, velocities
        self.obstacle_radii, self.obstacle_mask = radii, mask
        self.wall_normals, self.wall_offsets, self.wall_mask = normals, offsets, wall_mask
        self.obstacle_speeds, self.obstacle_boxes, self.obstacle_rebound = speeds, boxes, rebound


_MASKS: dict[int, NDArray[np.bool_]] = {}  # all-true (1, k) masks, shared and never written


def _frozen_ones(k: int) -> NDArray[np.bool_]:
    """An all-true read-only (1, k) mask.

    Read-only as a :class:`~cbf_gym.SafetyBatch`'s masks are, so that the N = 1 and the N-world faces call the kernels
    with the same array types (one compiled version, not two).
    """
    mask = np.ones((1, k), dtype=np.bool_)
    mask.setflags(write=False)
    return mask


def one_world(s: Any) -> OneWorld:
    """A :class:`~cbf_gym.SafetyState` seen as a one-world batch (the fields the engine reads), without copies."""
    return OneWorld(s.robot, s.obstacle_positions, s.obstacle_velocities, s.obstacle_radii, s.walls,
                    getattr(s, "obstacle_speeds", None), getattr(s, "obstacle_boxes", None),
                    getattr(s, "obstacle_rebound", None), s.goal)


@dataclass
class EngineResult:
    """One step of N worlds: views of the engine's buffers, valid until its next step.

    Attributes:
        u: Executed inputs (N, 2) [m/s, rad/s], finite.
        answer: The one-step filter's inputs (N, 2): the QP's answers, or their fallbacks.
        ok: The QP was solved (N,).
        shortcut: The proposal satisfied every row and went through unsolved (N,).
        active: Active barrier rows (N, M + W), obstacles then walls.
        min_h: Smallest real barrier value (N,) [m² obstacles, m walls].
        fallback: 0 none, 1 maximin, 2 brake (N,).
        delta: The CLF row's slack δ (N,) (0 without the row; NaN where the QP is infeasible).
        kind: Plan kinds as indices into :data:`~cbf_gym.control.horizon_kernels.PLAN_KINDS` (N,).
        clearance: Predicted clearance of the executed plan (N,) [m] (NaN without a layer).
        a_hat: The normalised barrier rows (N, M + W, 2).
        b_hat: Their right-hand sides (N, M + W).
    """

    u: F64
    answer: F64
    ok: B
    shortcut: B
    active: B
    min_h: F64
    fallback: NDArray[np.int64]
    delta: F64
    kind: NDArray[np.int8]
    clearance: F64
    a_hat: F64
    b_hat: F64


class FilterEngine:
    """The compiled filter of N worlds: one-step rows, exact QP, fallback and the horizon layer in one call.

    Args:
        params: Resolved parameters (the filter face's, after its overrides).
        n_worlds: N.
        barrier: ``"rear_axle"`` or ``"traditional"``.
        margin: Extra clearance on every safe radius [m].
        sampled_data: Tighten every row for the held control.
        on_infeasible: ``"fallback"``, ``"brake"`` or ``"none"`` (NaN-free: the caller raises on ``ok`` False).
        clf: Add the paper's relaxed CLF row and ½uᵀHu (solved exactly in the kernel; the batch must carry goals).
        layer: The horizon layer (its plans are the engine's state), or ``None`` for the one-step filter.
    """

    def __init__(self, params: Params, n_worlds: int, *, barrier: str = "rear_axle", margin: float = 0.0,
                 sampled_data: bool = True, on_infeasible: str = "fallback", layer: HorizonLayer | None = None,
                 clf: bool = False) -> None:
        if barrier not in ("rear_axle", "traditional"):
            raise ValueError(f"barrier must be 'rear_axle' or 'traditional', got {barrier!r}")
        if not math.isfinite(margin) or margin < 0:
            raise ValueError(f"margin must be finite and >= 0, got {margin!r}")
        if on_infeasible not in FALLBACK_CODES:
            raise ValueError(f"on_infeasible must be one of {tuple(FALLBACK_CODES)}, got {on_infeasible!r}")
        self.params, self.n, self.layer = params, int(n_worlds), layer
        lookahead = params.robot.lookahead if barrier == "rear_axle" else 0.0
        self.consts = filter_consts(params, lookahead, float(margin), bool(sampled_data), bool(clf))
        self.clf = bool(clf)
        self.on_infeasible = FALLBACK_CODES[on_infeasible]
        self._shape: tuple[int, int] | None = None
        self._no_given = (np.zeros((self.n, 2)), np.zeros(self.n, dtype=np.bool_))
        self._all_live = np.ones(self.n, dtype=np.bool_)

    def _buffers(self, m: int, w: int) -> None:
        n, nr = self.n, m + w
        layer = self.layer
        s1 = layer.steps + 1 if layer is not None else 1
        self._shape = (m, w)
        self._u = np.empty((n, 2))
        self._answer = np.empty((n, 2)) if layer is not None else self._u  # without a layer: the executed input
        self._ok, self._shortcut = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
        self._active, self._used = np.empty((n, nr), dtype=np.bool_), np.empty((n, nr), dtype=np.bool_)
        self._guard = np.empty((n, nr), dtype=np.bool_)
        self._min_h, self._clear, self._delta = np.empty(n), np.empty(n), np.empty(n)
        self._a_hat, self._b_hat = np.empty((n, nr, 2)), np.empty((n, nr))
        self._fallback, self._kind = np.empty(n, dtype=np.int64), np.full(n, KIND_NONE, dtype=np.int8)
        self._clear.fill(math.nan)
        self._track = np.empty((n, s1, m), dtype=np.complex128)
        self._cache = (np.empty((n, m), dtype=np.complex128), np.empty((n, m), dtype=np.complex128),
                       np.empty((n, m)))
        self._no_hints = (np.full((n, m), math.nan), np.full((n, m, 4), math.nan), np.zeros((n, m), dtype=np.int8))
        self.result = EngineResult(self._u, self._answer, self._ok, self._shortcut, self._active, self._min_h,
                                   self._fallback, self._delta, self._kind, self._clear, self._a_hat, self._b_hat)
        self._bad = np.empty(n, dtype=np.int64)
        self._onestep_tail = (self.consts, self.on_infeasible, self._u, self._ok, self._shortcut,
                              self._active, self._min_h, self._a_hat, self._b_hat, self._used, self._delta,
                              self._fallback,
                              self._bad)
        if layer is not None:
            layer.cache_ok[:] = False  # new buffers: nothing cached
            self._layer_args = (layer.predictors is None, self._track, self._a_hat, self._b_hat, self._guard,
                                layer.guard_unpredicted, layer.backups, layer._bq, layer._bdev, layer._grid,
                                layer.holds, layer.tails, layer._tq, layer._tdev, layer._q, layer.plan_k,
                                layer.plan_pos, layer.plan_seq, layer.sticky, *self._cache, layer.cache_ok, self._u,
                                self._kind, self._clear)

    @property
    def track(self) -> NDArray[np.complex128] | None:
        """The last step's obstacle tracks (N, S + 1, M) [m] (``None`` without a layer)."""
        return None if self.layer is None or self._shape is None else self._track

    def step(self, batch: Any, proposed: F64, live: B | None = None, given: tuple[F64, B] | None = None,
             states: Any = None) -> EngineResult:
        """Filter N physical proposals against the worlds of ``batch``.

        Args:
            batch: A :class:`~cbf_gym.SafetyBatch` (or anything with its fields; float64, C-contiguous).
            proposed: Physical proposals (N, 2) [m/s, rad/s], inside the input box.
            live: Worlds to decide (default all); the others get the one-step answer and kind ``"none"``.
            given: ``(u (N, 2), ok (N,))`` solved by another back end for the same rows (daqp, OSQP).
            states: With a user predictor: ``states(i)``, world i's :class:`~cbf_gym.SafetyState`.

        Returns:
            The :class:`EngineResult` (views of reused buffers).
        """
        radii, offsets = batch.obstacle_radii, batch.wall_offsets
        if self._shape != (radii.shape[1], offsets.shape[1]):
            self._buffers(radii.shape[1], offsets.shape[1])
        if live is None:
            live = self._all_live
        speeds, boxes, rebound = batch.obstacle_speeds, batch.obstacle_boxes, batch.obstacle_rebound
        if speeds is None or boxes is None or rebound is None:
            no = self._no_hints
            speeds = no[0] if speeds is None else speeds
            boxes = no[1] if boxes is None else boxes
            rebound = no[2] if rebound is None else rebound
        layer = self.layer
        if layer is not None and layer.predictors is not None:
            layer.user_tracks(batch, live, states, self._track)
        gu, gok = self._no_given if given is None else given
        robot, positions, velocities = batch.robot, batch.obstacle_positions, batch.obstacle_velocities
        omask, normals, wmask = batch.obstacle_mask, batch.wall_normals, batch.wall_mask
        # three compiled stages, each compiled on first use: the fallback only once a QP is infeasible, the layer
        # only for a filter that has one (a cold cache then compiles only what is used)
        nbad = onestep_kernel(robot, batch.goal, positions, velocities, radii, omask, normals, offsets, wmask,
                              proposed, live, given is not None, gu, gok, *self._onestep_tail)
        if nbad and self.on_infeasible == FALLBACK_CODES["fallback"]:
            _maximin(self._bad[:nbad], self._a_hat, self._b_hat, omask, wmask, self.consts, self._u, self._fallback)
        if layer is not None and not (nbad and self.on_infeasible == FALLBACK_CODES["none"]):
            # (with "none" the face raises on an infeasible world: no plan may move)
            decide_kernel(layer.consts, robot, proposed, self._answer, self._ok, live, positions, velocities, radii,
                          omask, speeds, boxes, rebound, normals, offsets, wmask, *self._layer_args)
        return self.result


