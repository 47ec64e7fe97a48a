"""The simulated soft arm (imports no rclpy): actuators, arm, lock-step hardware, a fake board.

``SimulatedArm(ArmConfig.default(), seed=0, batch=1)`` is the entry point (``ArmConfig``
and the kinematics live in ``softarm_common``); the actuator model (``ActuatorBank``,
``staircase_response``) is public for tests and analysis.
"""

from softarm_sim.actuator import ActuatorBank, StaircaseResponse, staircase_response
from softarm_sim.arm import MocapSample, SimulatedArm, SimulationError

__all__ = [
    "ActuatorBank",
    "MocapSample",
    "SimulatedArm",
    "SimulationError",
    "StaircaseResponse",
    "staircase_response",
]
