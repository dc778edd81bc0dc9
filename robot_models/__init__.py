"""What a robot is: kinematic tree, link inertias, DC motors, and its symbolic dynamics."""

from .actuators import ACTUATOR_FIELDS, Actuators
from .catalogue import LoadDefinition, default_arm_actuators, from_urdf, list_robots, load_robot, robot_load
from .consistency import InconsistentRobotError, check_model, check_robot
from .dynamics import Dynamics, derive
from .properties import SkewSymmetryReport, check_skew_symmetry, skew_symmetry_exact
from .regressor import Regressor, alpha_ak, augment
from .robot import STANDARD_PARAMETERS, ParameterDefinition, RLEDRobot, with_motors
from .spatial import UnsupportedJointError

__all__ = [
    "ACTUATOR_FIELDS",
    "Actuators",
    "Dynamics",
    "InconsistentRobotError",
    "LoadDefinition",
    "ParameterDefinition",
    "RLEDRobot",
    "Regressor",
    "STANDARD_PARAMETERS",
    "SkewSymmetryReport",
    "UnsupportedJointError",
    "alpha_ak",
    "augment",
    "check_model",
    "check_robot",
    "check_skew_symmetry",
    "skew_symmetry_exact",
    "default_arm_actuators",
    "derive",
    "from_urdf",
    "list_robots",
    "load_robot",
    "robot_load",
    "with_motors",
]
