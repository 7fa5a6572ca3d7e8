"""All physical, controller, simulation and solver parameters of cbf-gym, in one place.

Every parameter lives in a frozen, validated dataclass with its unit in the comment. The defaults are
the paper's Table I (Huang et al., "Obstacle Avoidance for Unicycle-Modelled Mobile Robots with
Time-varying Control Barrier Functions") plus the weights the paper leaves open (P, H, Q), which we
chose and verified on both paper scenarios (see ``DESIGN.md`` and ``tests/test_paper.py``).

The environment, the safety filter, the controllers and the docs all read these objects; nothing is
duplicated elsewhere. Invalid values raise :class:`ValueError` naming the field.

Example:
    >>> from cbf_gym.params import Params
    >>> params = Params()
    >>> params.robot.v_max
    2.0
    >>> params.controller.P.shape
    (3, 3)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

# Numerical tolerances of the QP paths: one place, read by the compiled kernels, the solver back ends and the oracles.
SHORTCUT_MARGIN = 1e-6  # [row units] a proposal this close to a barrier row goes through the solver (active row)
REDUNDANT_MARGIN = 1e-7  # [u units] a row is dropped only if every input in the box satisfies it by this
TINY_GRADIENT = 1e-12  # rows with ‖L_g h‖ below this are not normalised
FEAS_TOL = 1e-9  # [row units] primal (and dual) tolerance of a candidate of the exact solvers, as daqp's primal_tol
TINY_PIVOT = 1e-12  # smaller normalised-row norms are constant rows; smaller determinants are dependent sets
ACTIVE_TOL = 1e-6  # [row units] a barrier row within this of its bound counts as active
FALLBACK_REG = 1e-6  # regularisation weight on ‖u‖² and t² of the maximin fallback (keeps its Hessian definite)

__all__ = [
    "BarrierKind",
    "ControllerParams",
    "HorizonParams",
    "Params",
    "RobotParams",
    "SimParams",
    "SolverParams",
]

BarrierKind = Literal["rear_axle", "traditional", "hocbf"]
BARRIER_KINDS: tuple[str, ...] = ("rear_axle", "traditional", "hocbf")
BACKENDS: tuple[str, ...] = ("daqp", "osqp")


def _check_positive(obj: Any, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise TypeError(f"{type(obj).__name__}.{name} must be a real number, got {type(value).__name__}")
        if not math.isfinite(float(value)) or float(value) <= 0.0:
            raise ValueError(f"{type(obj).__name__}.{name} must be finite and > 0, got {value!r}")
        object.__setattr__(obj, name, float(value))


def _frozen_matrix(obj: Any, name: str, shape: tuple[int, int], positive_definite: bool) -> None:
    """Convert field ``name`` to a read-only float64 matrix and validate it."""
    raw = getattr(obj, name)
    try:
        mat = np.array(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{type(obj).__name__}.{name} must be a {shape} matrix of numbers") from exc
    if mat.shape != shape:
        raise ValueError(f"{type(obj).__name__}.{name} must have shape {shape}, got {mat.shape}")
    if not np.all(np.isfinite(mat)):
        raise ValueError(f"{type(obj).__name__}.{name} must be finite")
    if not np.allclose(mat, mat.T, rtol=0.0, atol=1e-12):
        raise ValueError(f"{type(obj).__name__}.{name} must be symmetric")
    if positive_definite and np.linalg.eigvalsh(mat).min() <= 0.0:
        raise ValueError(f"{type(obj).__name__}.{name} must be positive definite")
    mat.setflags(write=False)
    object.__setattr__(obj, name, mat)


@dataclass(frozen=True, eq=False)
class _Frozen:
    """Base with value equality that also works for the numpy matrix fields."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray):
                if not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    def __hash__(self) -> int:
        values = (getattr(self, f.name) for f in fields(self))
        return hash(tuple(v.tobytes() if isinstance(v, np.ndarray) else v for v in values))

    def replace(self, **changes: Any) -> Any:
        """Return a copy with ``changes`` applied (and validated)."""
        return replace(self, **changes)


@dataclass(frozen=True, eq=False)
class RobotParams(_Frozen):
    """The robot: a disc whose centre lies ``lookahead`` ahead of the rear-axle point.

    Attributes:
        radius: Robot disc radius r_r [m].
        lookahead: Distance l from the rear axle to the disc centre [m].
        v_max: Linear speed bound, v in [-v_max, v_max] [m/s].
        omega_max: Turn-rate bound, omega in [-omega_max, omega_max] [rad/s].
    """

    radius: float = 0.25  # [m]
    lookahead: float = 0.15  # [m]
    v_max: float = 2.0  # [m/s]
    omega_max: float = 1.5  # [rad/s]

    def __post_init__(self) -> None:
        _check_positive(self, "radius", "lookahead", "v_max", "omega_max")

    @property
    def u_max(self) -> NDArray[np.float64]:
        """Upper input bound (v_max [m/s], omega_max [rad/s])."""
        return np.array([self.v_max, self.omega_max])


@dataclass(frozen=True, eq=False)
class ControllerParams(_Frozen):
    """Weights and class-K gains of the CLF-CBF-QP.

    The QP is ``min ½uᵀHu + p·δ² + (u − u_ref)ᵀQ(u − u_ref)`` subject to the relaxed CLF row
    ``L_fV + L_gV·u + γV ≤ δ``, one CBF row ``L_fh + L_gh·u + ∂h/∂t + αh ≥ 0`` per obstacle and the box.

    Attributes:
        P: CLF weight on the pose error e = (x − x_g [m], y − y_g [m], θ − θ_g [rad]); symmetric positive
            definite with x/θ and y/θ cross terms [1/m², 1/(m·rad), 1/rad²].
        H: Control-effort weight on u = (v, ω) (symmetric positive semi-definite) [s²/m², s²/rad²].
        Q: Smoothing weight on u − u_ref (symmetric positive definite) [s²/m², s²/rad²].
        slack_weight: p, the weight of the CLF relaxation δ² [dimensionless].
        alpha: α, linear class-K gain of every CBF condition [1/s].
        gamma: γ, linear class-K gain of the CLF decay condition [1/s].
        hocbf_speed: Fixed linear speed of the HOCBF baseline (the paper's Remark 3) [m/s].
        intervention_threshold: ‖u_executed − u_proposed‖ above which a filter step counts as an
            intervention [in the units of u; mixed m/s and rad/s].
    """

    P: Any = ((0.06, 0.0, -0.06), (0.0, 1.0, 0.12), (-0.06, 0.12, 0.09))
    H: Any = ((0.03, 0.0), (0.0, 0.5))
    Q: Any = ((0.6, 0.0), (0.0, 0.5))
    slack_weight: float = 1000.0
    alpha: float = 1.5  # [1/s]
    gamma: float = 0.5  # [1/s]
    hocbf_speed: float = 1.0  # [m/s]
    intervention_threshold: float = 1e-3

    def __post_init__(self) -> None:
        _frozen_matrix(self, "P", (3, 3), positive_definite=True)
        _frozen_matrix(self, "H", (2, 2), positive_definite=False)
        if np.linalg.eigvalsh(self.H).min() < 0.0:
            raise ValueError("ControllerParams.H must be positive semi-definite")
        _frozen_matrix(self, "Q", (2, 2), positive_definite=True)
        _check_positive(self, "slack_weight", "alpha", "gamma", "hocbf_speed", "intervention_threshold")


@dataclass(frozen=True, eq=False)
class SimParams(_Frozen):
    """Time discretisation and episode length.

    Attributes:
        dt: Control period; the control is held constant (zero-order hold) over it [s].
        t_max: Episode length [s].
        goal_tolerance: Rear-axle distance to the goal that counts as arrival [m].
    """

    dt: float = 0.1  # [s]
    t_max: float = 30.0  # [s]
    goal_tolerance: float = 0.1  # [m]

    def __post_init__(self) -> None:
        _check_positive(self, "dt", "t_max", "goal_tolerance")
        if self.dt > self.t_max:
            raise ValueError(f"SimParams.dt ({self.dt}) must not exceed SimParams.t_max ({self.t_max})")

    @property
    def max_steps(self) -> int:
        """Number of control steps in one episode, round(t_max / dt)."""
        return round(self.t_max / self.dt)


@dataclass(frozen=True, eq=False)
class SolverParams(_Frozen):
    """QP back end and its accuracy settings.

    Attributes:
        backend: ``"daqp"`` (dense dual active-set, exact; the default, see README) or ``"osqp"``.
        max_barriers: Rows reserved for barriers (obstacles and walls); the sparsity pattern is fixed
            to this size so one solver instance is set up once [count].
        eps_abs: OSQP absolute tolerance; the exact polish step then removes the remaining error.
        eps_rel: OSQP relative tolerance.
        max_iter: Iteration limit of either back end; reaching it is a failure [count].
        polishing: Whether OSQP's answer is polished: the KKT system of its active set is solved
            exactly and accepted when primal and dual feasible (recommended).
        feasibility_tol: Largest constraint violation a returned solution may have; a worse one is
            reported as a failure [units of the normalised rows].
    """

    backend: str = "daqp"
    max_barriers: int = 16
    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    max_iter: int = 10000
    polishing: bool = True
    feasibility_tol: float = 1e-6

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"SolverParams.backend must be one of {BACKENDS}, got {self.backend!r}")
        for name in ("max_barriers", "max_iter"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"SolverParams.{name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        _check_positive(self, "eps_abs", "eps_rel", "feasibility_tol")
        if not isinstance(self.polishing, bool):
            raise TypeError("SolverParams.polishing must be a bool")


@dataclass(frozen=True, eq=False)
class HorizonParams(_Frozen):
    """The horizon-aware safety layer over the one-step QP (see :mod:`cbf_gym.control.horizon`).

    Every step the layer keeps a *verified plan*: the executed step followed by one backup manoeuvre,
    collision-free for ``horizon`` seconds against the predicted obstacles (checked at every step end,
    on chords between them, with the arc's deviation from its chord added as a margin).

    Attributes:
        horizon: T, the length of a verified plan [s]; 0 turns the layer off (the paper's one-step
            filter). Rounded to whole control steps.
        clearance_margin: Smallest predicted clearance a verified plan must keep [m] (absorbs the
            predictor's rounding; the env counts a collision below 0).
        backup_speeds: Speeds of the backup manoeuvres as fractions of v_max, each used ahead and astern,
            straight and with ±ω_max [fraction of v_max].
        switch_times: Lengths of the first segment of the two-segment backups (spin in place or a full
            turn, then straight) [s].
        search_speeds: Number of linear speeds in the candidate grid of the search (over [-v_max, v_max]).
        search_turns: Number of turn rates in the candidate grid (over [-ω_max, ω_max]).
        search_chunk: Candidates nearest the proposal verified in the search's first pass (and half as many,
            with every backup, in its last) [count].
        search_backups: Backups tried after each searched candidate: those that came closest to verifying
            the QP's answer [count].
        match_tolerance: Largest difference between a predicted and an observed obstacle position
            [m] or velocity [m/s] at which a user predictor's cached prediction may be kept.
        guard_unpredicted: Keep every executed input inside the one-step barrier rows of the obstacles the
            prediction cannot reproduce (a NaN speed hint, or no hints at all) whenever the QP is feasible,
            so the layer is held to the paper's filter's safe set for them.
        hold_times: How long a searched input may be held before its backup, in the *held search* that runs when
            the one-step-then-backup search finds nothing and the last verified plan has under ``hold_refresh``
            left, or standing still where it ends would not stay clear to the horizon's end [s] (empty: no held
            search).
        hold_refresh: Remaining length of the last verified plan below which the held search runs [s].
        hold_tails: (speeds, turn rates) of the grid of the held search's second segments, each input held to
            the horizon's end (over the input box).
    """

    horizon: float = 3.0  # [s]
    clearance_margin: float = 1e-4  # [m]
    backup_speeds: tuple[float, ...] = (1.0, 0.5)  # [fraction of v_max]
    switch_times: tuple[float, ...] = (0.5, 1.0)  # [s]
    search_speeds: int = 9
    search_turns: int = 7
    search_chunk: int = 16
    search_backups: int = 6
    match_tolerance: float = 1e-6  # [m], [m/s]
    guard_unpredicted: bool = True
    hold_times: tuple[float, ...] = (0.3, 0.6, 1.0, 1.5)  # [s]
    hold_refresh: float = 1.0  # [s]
    hold_tails: tuple[int, int] = (9, 7)

    def __post_init__(self) -> None:
        for name in ("horizon", "clearance_margin", "hold_refresh"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise TypeError(f"HorizonParams.{name} must be a real number, got {type(value).__name__}")
            if not math.isfinite(float(value)) or float(value) < 0.0:
                raise ValueError(f"HorizonParams.{name} must be finite and >= 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        _check_positive(self, "match_tolerance")
        if not isinstance(self.guard_unpredicted, (bool, np.bool_)):
            raise TypeError(f"HorizonParams.guard_unpredicted must be a bool, got {self.guard_unpredicted!r}")
        object.__setattr__(self, "guard_unpredicted", bool(self.guard_unpredicted))
        for name, upper in (("backup_speeds", 1.0), ("switch_times", math.inf), ("hold_times", math.inf)):
            raw = getattr(self, name)
            try:
                values = tuple(float(v) for v in raw)
            except (TypeError, ValueError) as exc:
                raise TypeError(f"HorizonParams.{name} must be a sequence of numbers, got {raw!r}") from exc
            bad = any(not math.isfinite(v) or v <= 0.0 or v > upper for v in values)
            if bad or (not values and name != "hold_times"):
                raise ValueError(f"HorizonParams.{name} must be {'' if name == 'hold_times' else 'non-empty, '}each in "
                                 f"(0, {upper:g}], got {raw!r}")
            object.__setattr__(self, name, values)
        tails = self.hold_tails
        if (not isinstance(tails, (tuple, list)) or len(tails) != 2
                or any(isinstance(t, bool) or not isinstance(t, (int, np.integer)) or t < 1 for t in tails)):
            raise ValueError(f"HorizonParams.hold_tails must be two integers >= 1, got {tails!r}")
        object.__setattr__(self, "hold_tails", (int(tails[0]), int(tails[1])))
        for name in ("search_speeds", "search_turns", "search_chunk", "search_backups"):
            value, low = getattr(self, name), 1 if name in ("search_chunk", "search_backups") else 2
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise ValueError(f"HorizonParams.{name} must be an integer >= {low}, got {value!r}")
            object.__setattr__(self, name, int(value))

    def steps(self, dt: float) -> int:
        """The horizon in control steps, round(T / dt) (0: the layer is off)."""
        return round(self.horizon / dt)

    def hold_steps(self, dt: float) -> tuple[int, ...]:
        """The held search's hold lengths in steps: each ``hold_times`` rounded, within [2, S − 1], no repeats."""
        s = self.steps(dt)
        return tuple(sorted({min(s - 1, max(2, round(t / dt))) for t in self.hold_times})) if s > 2 else ()


@dataclass(frozen=True, eq=False)
class Params(_Frozen):
    """The complete parameter set: robot, controller, simulation and solver.

    Attributes:
        robot: Geometry and input bounds.
        controller: QP weights and gains.
        sim: Time step and horizon.
        solver: QP back end settings.
        horizon: The horizon-aware safety layer of the filter.
    """

    robot: RobotParams = field(default_factory=RobotParams)
    controller: ControllerParams = field(default_factory=ControllerParams)
    sim: SimParams = field(default_factory=SimParams)
    solver: SolverParams = field(default_factory=SolverParams)
    horizon: HorizonParams = field(default_factory=HorizonParams)

    def __post_init__(self) -> None:
        for name, cls in (
            ("robot", RobotParams),
            ("controller", ControllerParams),
            ("sim", SimParams),
            ("solver", SolverParams),
            ("horizon", HorizonParams),
        ):
            if not isinstance(getattr(self, name), cls):
                raise TypeError(f"Params.{name} must be a {cls.__name__}")

    def table(self) -> list[tuple[str, str, str]]:
        """Rows (symbol, meaning, value with unit) of the parameter table, for docs and notebooks."""
        r, c, s = self.robot, self.controller, self.sim
        return [
            ("r_r", "robot radius", f"{r.radius:g} m"),
            ("l", "rear axle to centre", f"{r.lookahead:g} m"),
            ("v_max", "max linear speed", f"{r.v_max:g} m/s"),
            ("ω_max", "max angular speed", f"{r.omega_max:g} rad/s"),
            ("p", "slack weight", f"{c.slack_weight:g}"),
            ("α", "CBF class-K gain", f"{c.alpha:g} 1/s"),
            ("γ", "CLF class-K gain", f"{c.gamma:g} 1/s"),
            ("Δt", "time step", f"{s.dt:g} s"),
            ("t_max", "episode length", f"{s.t_max:g} s"),
            ("P", "CLF weight", np.array2string(c.P, separator=", ")),
            ("H", "effort weight", np.array2string(c.H, separator=", ")),
            ("Q", "smoothing weight", np.array2string(c.Q, separator=", ")),
        ]
