"""cbf-gym: unicycle navigation with a CLF-CBF-QP safety filter that reports every intervention.

Importing the package registers its Gymnasium environments (``cbf_gym/<Name>-v0``).
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

from cbf_gym.control.controllers import CLFCBFQP
from cbf_gym.control.trajectory import Trajectory
from cbf_gym.core.certificates import Walls
from cbf_gym.envs import register_envs
from cbf_gym.envs.simulation import simulate
from cbf_gym.params import ControllerParams, Params, RobotParams, SimParams, SolverParams
from cbf_gym.safety_state import SafetyBatch, SafetyState
from cbf_gym.world.scenarios import Scenario, paper_dynamic, paper_static
from cbf_gym.wrappers import InfeasibleQPError, SafetyFilter, VectorSafetyFilter

try:
    __version__ = _version("cbf-gym")  # the installed distribution's, so pyproject.toml holds it once
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

register_envs()

__all__ = [
    "CLFCBFQP",
    "ControllerParams",
    "InfeasibleQPError",
    "Params",
    "RobotParams",
    "SafetyBatch",
    "SafetyFilter",
    "SafetyState",
    "Scenario",
    "SimParams",
    "SolverParams",
    "Trajectory",
    "VectorSafetyFilter",
    "Walls",
    "__version__",
    "paper_dynamic",
    "paper_static",
    "simulate",
]
