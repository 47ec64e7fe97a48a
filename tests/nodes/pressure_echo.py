"""Test node: republishes every ``pressure_command`` it hears on ``pressure_echo``."""

import sys

from rclpy.node import Node

from softarm_common.ros import COMMAND_QOS, run_node
from softarm_msgs.msg import PressureCommand


class PressureEcho(Node):
    """Echoes pressure commands back, untouched."""

    def __init__(self) -> None:
        super().__init__("pressure_echo")
        self._out = self.create_publisher(PressureCommand, "pressure_echo", COMMAND_QOS)
        self.create_subscription(
            PressureCommand, "pressure_command", self._out.publish, COMMAND_QOS
        )
        self.get_logger().info("echoing pressure_command on pressure_echo")


if __name__ == "__main__":
    sys.exit(run_node(PressureEcho))
