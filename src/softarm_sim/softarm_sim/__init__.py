"""The simulated soft arm (imports no rclpy): actuators, arm, lock-step hardware, a fake board.

``SimulatedArm(SimulatorConfig.default(), seed=0, batch=1)`` is the entry point: a
simulator file (``softarm_sim.config``, ``config/sim_arm.yaml``) names the arm
description it plays (``softarm_common.arm``) and adds the mechanics; the seed picks
the instance. The actuator model (``ActuatorBank``, ``staircase_response``) is public
for tests and analysis.
"""

from softarm_sim.actuator import ActuatorBank, StaircaseResponse, staircase_response
from softarm_sim.arm import MocapSample, SimulatedArm, SimulationError
from softarm_sim.config import SimulatorConfig

__all__ = [
    "ActuatorBank",
    "MocapSample",
    "SimulatedArm",
    "SimulationError",
    "SimulatorConfig",
    "StaircaseResponse",
    "staircase_response",
]
