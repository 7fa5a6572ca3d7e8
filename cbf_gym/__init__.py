"""cbf-gym: unicycle navigation with a CLF-CBF-QP safety filter that reports every intervention.

Importing the package registers its Gymnasium environments (``cbf_gym/<Name>-v0``).
"""

from cbf_gym.controllers import CLFCBFQP, Walls
from cbf_gym.params import ControllerParams, Params, RobotParams, SimParams, SolverParams
from cbf_gym.scenarios import Scenario, paper_dynamic, paper_static
from cbf_gym.simulation import Trajectory, simulate

__version__ = "0.1.0"

__all__ = [
    "CLFCBFQP",
    "ControllerParams",
    "Params",
    "RobotParams",
    "Scenario",
    "SimParams",
    "SolverParams",
    "Trajectory",
    "Walls",
    "__version__",
    "paper_dynamic",
    "paper_static",
    "simulate",
]
