"""Test node: ``chatter.py talk S`` publishes a String for S seconds; ``listen S`` waits for one.

``listen`` prints ``heard`` and exits 0 on the first message, or prints ``silence`` and
exits 1 after S seconds. The multi-machine test runs one of each in its own network
namespace.
"""

import sys
import time

import rclpy
from std_msgs.msg import String


def main() -> int:
    """Talk or listen on ``chatter`` for the given seconds."""
    mode, seconds = sys.argv[1], float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node(f"chatter_{mode}")
    heard: list[String] = []
    if mode == "talk":
        publisher = node.create_publisher(String, "chatter", 10)
    else:
        node.create_subscription(String, "chatter", heard.append, 10)
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not heard:
        if mode == "talk":
            publisher.publish(String(data="across"))
        rclpy.spin_once(node, timeout_sec=0.1)
    node.destroy_node()
    rclpy.try_shutdown()
    if mode == "talk":
        return 0
    print("heard" if heard else "silence", flush=True)
    return 0 if heard else 1


if __name__ == "__main__":
    sys.exit(main())
