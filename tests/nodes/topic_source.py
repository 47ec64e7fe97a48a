"""Test node: a best-effort PressureCommand stream at 20 Hz and a latched String.

Gives ``softarm topic`` something live to list, echo and measure: a reliable
subscriber would not match the stream, and a volatile one would miss the
latched message, so both test that the tools pick the publishers' QoS.
"""

import sys

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import String

from softarm_common.ros import run_node, to_stamp
from softarm_msgs.msg import PressureCommand

#: What the stream publishes, every time.
PRESSURES_KPA = [1.0, 2.0, 3.0, 4.0, 5.0, 6.5]
STAMP_NS = 1_765_000_000_000_000_001


class TopicSource(Node):
    """Publishes the stream from a timer and the latched message once."""

    def __init__(self) -> None:
        super().__init__("topic_source")
        stream = self.create_publisher(PressureCommand, "pressure_stream", qos_profile_sensor_data)
        message = PressureCommand(pressure_kpa=PRESSURES_KPA)
        message.header.stamp = to_stamp(STAMP_NS)
        message.header.frame_id = "softarm_base"
        self.create_timer(0.05, lambda: stream.publish(message))
        latched_qos = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self._latched = self.create_publisher(String, "latched", latched_qos)
        self._latched.publish(String(data="hello: there"))
        self.get_logger().info("publishing pressure_stream at 20 Hz and latched")


if __name__ == "__main__":
    sys.exit(run_node(TopicSource))
