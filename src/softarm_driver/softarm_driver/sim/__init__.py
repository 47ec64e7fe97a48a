"""The simulated soft arm (imports no rclpy): configuration, kinematics, actuators, arm.

``SimulatedArm(ArmConfig.default(), seed=0, batch=1)`` is the entry point; the pure
kinematics helpers (``tip_from_lengths`` and friends) and the actuator model
(``ActuatorBank``, ``staircase_response``) are public for tests and analysis.
"""

from softarm_driver.sim.actuator import ActuatorBank, StaircaseResponse, staircase_response
from softarm_driver.sim.arm import MocapSample, SimulatedArm, SimulationError
from softarm_driver.sim.config import ArmConfig, default_config_path
from softarm_driver.sim.kinematics import (
    arm_curvatures,
    compose,
    curvature_from_lengths,
    lengths_from_curvature,
    quat_conjugate,
    quat_from_rotation_vector,
    quat_multiply,
    quat_rotate,
    ring_directions,
    segment_transform,
    tip_from_curvatures,
    tip_from_lengths,
)

__all__ = [
    "ActuatorBank",
    "ArmConfig",
    "MocapSample",
    "SimulatedArm",
    "SimulationError",
    "StaircaseResponse",
    "arm_curvatures",
    "compose",
    "curvature_from_lengths",
    "default_config_path",
    "lengths_from_curvature",
    "quat_conjugate",
    "quat_from_rotation_vector",
    "quat_multiply",
    "quat_rotate",
    "ring_directions",
    "segment_transform",
    "staircase_response",
    "tip_from_curvatures",
    "tip_from_lengths",
]
