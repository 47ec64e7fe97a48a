"""Test node: one writable parameter and one read-only one, declared as our nodes do.

Every parameter of the project's nodes is read-only (they are read once, at
start), so ``softarm param set`` needs this node to show a set that succeeds.
"""

import sys

from rclpy.node import Node

from softarm_common.ros import declare, run_node


class ParamHolder(Node):
    """Declares ``gain`` (writable, 0 to 10) and ``mode`` (read-only, z_up or y_up)."""

    def __init__(self) -> None:
        super().__init__("param_holder")
        declare(self, "gain", 1.5, "a writable gain", lo=0.0, hi=10.0, read_only=False)
        declare(self, "mode", "z_up", "a read-only choice", choices=["z_up", "y_up"])
        declare(self, "limits", [1, 2, 3], "a writable integer array", read_only=False)
        self.get_logger().info("holding parameters")


if __name__ == "__main__":
    sys.exit(run_node(ParamHolder))
