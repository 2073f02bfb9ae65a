"""pdr-gym: a prismatic Delta (3-PSS) parallel robot as a Gymnasium benchmark."""

from pdr_gym.errors import ConfigError, PDRError, SimulationError, UnreachablePoseError
from pdr_gym.params import RobotParams
from pdr_gym.kinematics import forward_kinematics, inverse_kinematics, jacobian
from pdr_gym.dynamics import forward_dynamics, inverse_dynamics
from pdr_gym.envs import ENV_ID  # registers PDR-Track-v0

__version__ = "0.1.0"

__all__ = [
    "RobotParams",
    "inverse_kinematics",
    "forward_kinematics",
    "jacobian",
    "inverse_dynamics",
    "forward_dynamics",
    "ConfigError",
    "PDRError",
    "SimulationError",
    "UnreachablePoseError",
    "ENV_ID",
]
