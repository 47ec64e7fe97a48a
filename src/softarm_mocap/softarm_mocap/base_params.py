"""The arm base's parameters, declared alike by every node that puts mocap poses in softarm_base.

``mocap_node`` (the tip in the base frame) and ``task_node`` (tracked bodies in the
base frame) both take the base from a tracked body or, without one, from a fixed
transform; one declaration keeps the names, defaults and checks the same.
"""

from __future__ import annotations

from rclpy.node import Node

from softarm_common.errors import ConfigError
from softarm_common.ros import declare
from softarm_mocap.bodies import DEFAULT_BASE_BODY
from softarm_mocap.frames import Pose, invalid_reason


def declare_base(node: Node) -> tuple[str, Pose]:
    """Declare ``base_body`` and ``base_transform`` on ``node``; return the body and the pose."""
    base_body = declare(
        node,
        "base_body",
        DEFAULT_BASE_BODY,
        "tracker (rigid body) name of the arm base; '' = the fixed base_transform",
    )
    values = declare(
        node,
        "base_transform",
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        "pose of softarm_base in the Z-up world when base_body is empty: x y z (m) qx qy qz qw",
    )
    return base_body, base_pose(values)


def base_pose(values: list[float]) -> Pose:
    """The fixed base transform parameter as a pose, or a ConfigError naming it."""
    if len(values) != 7:
        raise ConfigError(
            f"parameter 'base_transform' needs 7 numbers x y z qx qy qz qw, got {len(values)}"
        )
    reason = invalid_reason(values[:3], values[3:])
    if reason is not None:
        raise ConfigError(f"parameter 'base_transform' {values} is not a pose: {reason}")
    return Pose.of(values[:3], values[3:])
