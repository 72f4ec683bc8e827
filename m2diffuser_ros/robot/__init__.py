"""Robot model: URDF, batched differentiable kinematics, surface points, limits, self-collision."""

from .model import (
    ARM_JOINTS,
    BASE_JOINTS,
    DOF,
    JOINT_NAMES,
    STEP_LIMITS,
    RobotConfig,
    RobotModel,
    check_configuration,
    default_urdf_path,
    home_configuration,
)

__all__ = [
    "ARM_JOINTS", "BASE_JOINTS", "DOF", "JOINT_NAMES", "STEP_LIMITS", "RobotConfig", "RobotModel",
    "check_configuration", "default_urdf_path", "home_configuration",
]
