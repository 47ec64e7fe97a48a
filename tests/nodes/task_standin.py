"""Test node: stands in for ik_controller, the effector and the valves' vent service.

Follows ``target`` like a perfect arm: every 0.1 s it publishes a ``controller_state``
aimed at the latest target, measuring the target of the state before (where the
last command took the tip). It offers ``effector`` (SetBool), ``vent`` and
``ik_controller/stop`` (Trigger) and logs every call, so a test reads what the task
node asked, in order. ``refuse_effector`` makes the effector refuse.
"""

import math
import sys

from geometry_msgs.msg import Point, PointStamped
from rclpy.node import Node
from std_srvs.srv import SetBool, Trigger

from softarm_common.ros import STATE_QOS, declare, run_node
from softarm_msgs.msg import ControllerState


class TaskStandIn(Node):
    """A perfect controller, an effector and a vent service, logging each call."""

    def __init__(self) -> None:
        super().__init__("task_standin")
        self.refuse = declare(self, "refuse_effector", False, "the effector refuses")
        self.state_pub = self.create_publisher(ControllerState, "controller_state", STATE_QOS)
        self.create_subscription(PointStamped, "target", self.on_target, STATE_QOS)
        self.create_service(SetBool, "effector", self.on_effector)
        self.create_service(Trigger, "vent", lambda _q, r: self.called("vent", r))
        self.create_service(Trigger, "ik_controller/stop", lambda _q, r: self.called("stop", r))
        self.create_timer(0.1, self.step)
        self.target: Point | None = None
        self.previous = Point(x=math.nan, y=math.nan, z=math.nan)
        self.steps = 0
        self.stopped = False
        self.get_logger().info("stand-in ready")

    def on_target(self, msg: PointStamped) -> None:
        self.target = msg.point

    def step(self) -> None:
        if self.target is None or self.stopped:
            return
        state = ControllerState(step=self.steps, trajectory="target", target=self.target)
        state.measured = self.previous
        state.header.stamp = self.get_clock().now().to_msg()
        self.state_pub.publish(state)
        self.previous = self.target
        self.steps += 1

    def on_effector(self, request: SetBool.Request, response: SetBool.Response):
        action = "grip" if request.data else "release"
        response.success = not self.refuse
        response.message = "refused" if self.refuse else f"{action} done"
        self.get_logger().info(f"effector call: {action}")
        return response

    def called(self, what: str, response: Trigger.Response) -> Trigger.Response:
        self.stopped = self.stopped or what == "stop"
        response.success = True
        response.message = f"{what} done"
        self.get_logger().info(f"service call: {what}")
        return response


if __name__ == "__main__":
    sys.exit(run_node(TaskStandIn))
