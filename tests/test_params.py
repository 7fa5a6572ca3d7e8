"""Parameter validation: every bad field is rejected with an error naming it."""

import numpy as np
import pytest

from cbf_gym.core.inputs import as_vector
from cbf_gym.params import ControllerParams, Params, RobotParams, SimParams, SolverParams


def test_defaults_are_the_papers_table():
    p = Params()
    assert (p.robot.radius, p.robot.lookahead, p.robot.v_max, p.robot.omega_max) == (0.25, 0.15, 2.0, 1.5)
    c = p.controller
    assert (c.slack_weight, c.alpha, c.gamma) == (1000.0, 1.5, 0.5)
    assert (p.sim.dt, p.sim.t_max, p.sim.max_steps) == (0.1, 30.0, 300)
    # P has the x/θ and y/θ cross terms the paper requires (Remark 1) and is positive definite.
    assert c.P[0, 2] != 0 and c.P[1, 2] != 0
    assert np.linalg.eigvalsh(c.P).min() > 0


@pytest.mark.parametrize("field", ["radius", "lookahead", "v_max", "omega_max"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("nan"), float("inf")])
def test_robot_rejects_non_positive(field, value):
    with pytest.raises(ValueError, match=rf"RobotParams\.{field}"):
        RobotParams(**{field: value})


@pytest.mark.parametrize("field", ["slack_weight", "alpha", "gamma", "hocbf_speed"])
def test_controller_rejects_non_positive_gains(field):
    with pytest.raises(ValueError, match=rf"ControllerParams\.{field}"):
        ControllerParams(**{field: -0.5})


@pytest.mark.parametrize(
    "P",
    [
        np.eye(3) * -1,  # negative definite
        np.diag([1.0, 1.0, 0.0]),  # only semi-definite
        [[1, 0, 2], [0, 1, 0], [2, 0, 1]],  # symmetric, indefinite
        [[1, 0, 0.1], [0, 1, 0], [0, 0, 1]],  # not symmetric
        np.eye(2),  # wrong shape
        [[1, 0, np.nan], [0, 1, 0], [np.nan, 0, 1]],
    ],
)
def test_controller_rejects_bad_P(P):
    with pytest.raises(ValueError, match=r"ControllerParams\.P"):
        ControllerParams(P=P)


def test_controller_rejects_bad_Q_and_H():
    with pytest.raises(ValueError, match=r"ControllerParams\.Q"):
        ControllerParams(Q=np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"ControllerParams\.H"):
        ControllerParams(H=-np.eye(2))
    with pytest.raises(TypeError, match=r"ControllerParams\.P"):
        ControllerParams(P="not a matrix")


def test_type_errors_name_the_field():
    with pytest.raises(TypeError, match=r"RobotParams\.radius"):
        RobotParams(radius="big")
    with pytest.raises(TypeError, match=r"RobotParams\.radius"):
        RobotParams(radius=True)
    with pytest.raises(TypeError, match=r"Params\.robot"):
        Params(robot=SimParams())


def test_sim_and_solver_validation():
    with pytest.raises(ValueError, match=r"SimParams\.dt"):
        SimParams(dt=0.0)
    with pytest.raises(ValueError, match=r"SimParams\.dt"):
        SimParams(dt=5.0, t_max=1.0)
    with pytest.raises(ValueError, match=r"SolverParams\.backend"):
        SolverParams(backend="ipopt")
    with pytest.raises(ValueError, match=r"SolverParams\.max_barriers"):
        SolverParams(max_barriers=0)
    with pytest.raises(ValueError, match=r"SolverParams\.eps_abs"):
        SolverParams(eps_abs=-1.0)


def test_frozen_read_only_and_hashable():
    c = ControllerParams()
    with pytest.raises(AttributeError):
        c.alpha = 2.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        c.P[0, 0] = 5.0  # the matrix is read-only
    assert c == ControllerParams() and hash(c) == hash(ControllerParams())
    assert c.replace(alpha=2.0).alpha == 2.0 and c.alpha == 1.5
    with pytest.raises(ValueError, match="alpha"):
        c.replace(alpha=0.0)


def test_as_vector():
    assert as_vector([1, 2], 2, "goal").dtype == np.float64
    with pytest.raises(ValueError, match="goal"):
        as_vector([1, 2, 3], 2, "goal")
    with pytest.raises(ValueError, match="goal"):
        as_vector([1, np.nan], 2, "goal")
    with pytest.raises(TypeError, match="goal"):
        as_vector(["a", object()], 2, "goal")


def test_table_lists_every_paper_parameter():
    symbols = [row[0] for row in Params().table()]
    for s in ("r_r", "l", "v_max", "ω_max", "p", "α", "γ", "Δt", "t_max", "P", "H", "Q"):
        assert s in symbols
