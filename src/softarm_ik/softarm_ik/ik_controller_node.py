"""``ik_controller``: the inverse controller node, one pressure command every period.

Loads a model through the torch-free runtime, refuses one trained on another arm,
then follows the ``target`` topic or runs a named trajectory mapped into the
workspace the model was trained on. Commands go out at ``first + k * period_s`` on the
node's clock (simulated time honoured; in a lock-step simulation each command lets
the clock move one period on). The control itself is ``softarm_ik.control.controller``.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from geometry_msgs.msg import Point, PointStamped, PoseStamped
from nav_msgs.msg import Path
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from softarm_common.arm import ArmConfig
from softarm_common.errors import ConfigError
from softarm_common.ros import (
    COMMAND_QOS,
    POSE_QOS,
    STATE_QOS,
    Diagnostics,
    declare,
    from_stamp,
    run_node,
)
from softarm_common.ros.diagnostics import ERROR, OK, WARN
from softarm_common.ros.gate import SubscriberGate
from softarm_ik.control import runtime
from softarm_ik.control.controller import InverseController
from softarm_ik.control.trajectories import LEAD_IN, LEAD_IN_STEPS, Workspace, trajectory_targets
from softarm_msgs.msg import ControllerState, PressureCommand

#: Trajectory label when following the ``target`` topic.
FOLLOW = "target"
#: Closed loop: longest wall-clock wait for the pose that ends a period.
POSE_WAIT_S = 0.2

LATCHED_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


class IkController(Node):
    """Publishes ``pressure_command`` and ``controller_state`` once per period."""

    def __init__(self) -> None:
        super().__init__("ik_controller")
        model_path = declare(self, "model", "", "model file written by softarm_train")
        arm_path = declare(
            self, "arm_config", "", "arm configuration YAML of this arm ('' = packaged default)"
        )
        trajectory = declare(
            self,
            "trajectory",
            "",
            "circle, u_shape, figure8, star, or a path file of 'x y' rows; '' = follow target",
        )
        n_steps = declare(
            self, "n_steps", 40, "commands per pass of a trajectory", lo=4, hi=100000
        )
        loops = declare(
            self, "loops", 1, "passes of the trajectory before stopping", lo=1, hi=1000
        )
        fill = declare(
            self, "fill", 0.6, "share of the workspace extent a path uses", lo=0.05, hi=1.0
        )
        self.lead_in_steps = declare(
            self,
            "lead_in_steps",
            LEAD_IN_STEPS,
            "commands at the path's start before it is run",
            lo=0,
            hi=100,
        )
        self.period_s = declare(
            self, "period_s", 3.0, "seconds between commands", lo=0.05, hi=60.0
        )
        closed_loop = declare(
            self, "closed_loop", False, "correct commands with the measured tip_pose"
        )
        bias_gain = declare(
            self,
            "bias_gain",
            0.4,
            "closed loop: low-pass gain of the model-error estimate",
            lo=0.01,
            hi=1.0,
        )
        self.stale_s = declare(
            self,
            "mocap_stale_s",
            4.5,
            "a tip_pose older than this is stale (open loop)",
            lo=0.1,
            hi=600.0,
        )
        max_kpa = declare(
            self,
            "max_pressure_kpa",
            250.0,
            "highest pressure ever commanded, kPa",
            lo=0.0,
            hi=250.0,
        )
        pose_reliable = declare(self, "pose_reliable", False, "subscribe tip_pose reliable")
        self.exit_when_done = declare(
            self, "exit_when_done", True, "end the node once the trajectory is done"
        )
        self.wait_for_recorder = declare(
            self,
            "wait_for_recorder",
            False,
            "start only once a recorder subscribes to every topic of the run",
        )

        if not model_path:
            raise ConfigError("parameter 'model' is empty: give the model file to run")
        self.model = runtime.load(model_path)
        self.model.check_arm(ArmConfig.load(arm_path or None))
        if not self.model.workspace:
            raise ConfigError(f"{model_path} records no workspace: retrain it with softarm_train")
        workspace = Workspace.from_dict(self.model.workspace)
        self.controller = InverseController(
            self.model,
            workspace,
            max_pressure_kpa=min(max_kpa, self.model.max_pressure_kpa),
            closed_loop=closed_loop,
            bias_gain=bias_gain,
        )
        self.plan: list[tuple[str, np.ndarray]] = []
        self.trajectory = trajectory
        if trajectory:
            _, targets = trajectory_targets(trajectory, workspace, n_steps, fill)
            label = trajectory if "/" not in trajectory and "." not in trajectory else "path_file"
            self.plan = [(LEAD_IN, targets[0])] * self.lead_in_steps
            self.plan += [(label, t) for t in np.tile(targets, (loops, 1))]

        self.command_pub = self.create_publisher(PressureCommand, "pressure_command", COMMAND_QOS)
        self.state_pub = self.create_publisher(ControllerState, "controller_state", STATE_QOS)
        self.path_pub = self.create_publisher(Path, "mapped_path", LATCHED_QOS)
        self.diagnostics = Diagnostics(self, hardware_id=model_path)
        self.create_subscription(
            PoseStamped, "tip_pose", self.on_pose, STATE_QOS if pose_reliable else POSE_QOS
        )
        self.create_subscription(PointStamped, "target", self.on_target, STATE_QOS)
        self.create_subscription(ClockMsg, "/clock", lambda _msg: self.tick(), 10)
        self.create_timer(0.05, self.tick, clock=Clock(clock_type=ClockType.STEADY_TIME))

        # The valves hear the commands; a recorder, when asked, every topic of the run.
        wanted = {"pressure_command": 1}
        if self.wait_for_recorder:
            wanted = {
                "pressure_command": 2,
                "controller_state": 1,
                "tip_pose": 2,
                "valve_state": 1,
            }
        self.listeners = SubscriberGate(self, wanted)
        self.step_index = 0
        self.first_ns: int | None = None
        self.target_m: np.ndarray | None = None
        self.pose_m: np.ndarray | None = None
        self.pose_ns = 0
        self.pose_stamp_ns = 0
        self.awaiting_pose_since: float | None = None
        self.stale_warned = False
        self.done = False
        self.finished = False
        self.counts = {"projected": 0, "model_errors": 0, "closed_loop_steps": 0}
        if self.plan:
            self.publish_path([t for _, t in self.plan])
        mode = "closed loop" if closed_loop else "open loop"
        what = (
            f"trajectory {trajectory} ({len(self.plan)} steps)"
            if self.plan
            else "the target topic"
        )
        self.get_logger().info(
            f"model {model_path} (arm {self.model.fingerprint}), {mode}, following {what}, "
            f"one command every {self.period_s} s"
        )

    def on_pose(self, msg: PoseStamped) -> None:
        """Keep the latest measured tip position (a command may be waiting for it)."""
        p = msg.pose.position
        self.pose_m = np.array([p.x, p.y, p.z])
        self.pose_ns = self.get_clock().now().nanoseconds
        self.pose_stamp_ns = from_stamp(msg.header.stamp)
        if self.awaiting_pose_since is not None:
            self.tick()

    def on_target(self, msg: PointStamped) -> None:
        """Follow a target from the topic (ignored while a trajectory runs)."""
        if not self.plan:
            self.target_m = np.array([msg.point.x, msg.point.y, msg.point.z])

    def tick(self) -> None:
        """Publish the next command when it is due."""
        if self.done:
            return
        now_ns = self.get_clock().now().nanoseconds
        if self.first_ns is None:
            if now_ns == 0 or not self.listeners.check():
                return  # no clock yet, or nobody to command (or to record) yet
            if not self.plan and self.target_m is None:
                return
            self.first_ns = now_ns
        due_ns = self.first_ns + round(self.step_index * self.period_s * 1e9)
        if now_ns < due_ns:
            return
        if self.plan and self.step_index >= len(self.plan):
            # The last command's period has passed: its result is measured and recorded.
            self.get_logger().info(f"trajectory {self.trajectory} done: {self.step_index} steps")
            self.done = True
            self.finished = self.exit_when_done
            return
        if self.awaiting_end_of_period(due_ns):
            return
        label, target = self.plan[self.step_index] if self.plan else (FOLLOW, self.target_m)
        self.command(label, target, now_ns)

    def awaiting_end_of_period(self, due_ns: int) -> bool:
        """In closed loop, hold a due command briefly for the pose stamped at its time.

        The pose that ends a period and the clock tick that makes the next command due
        travel on different topics; waiting for the former (at most
        ``POSE_WAIT_S`` of wall time, the clock holds still in lock-step anyway) makes
        the step use the tip where the period ended, every run alike.
        """
        if not self.controller.closed_loop or self.step_index == 0 or self.pose_m is None:
            return False
        if self.pose_stamp_ns >= due_ns:
            self.awaiting_pose_since = None
            return False
        now = time.monotonic()
        if self.awaiting_pose_since is None:
            self.awaiting_pose_since = now
        if now - self.awaiting_pose_since < POSE_WAIT_S:
            return True
        self.awaiting_pose_since = None
        return False

    def measured(self, now_ns: int) -> np.ndarray | None:
        """The latest tip position, or None when there is none or it is stale."""
        fresh = self.pose_m is not None and now_ns - self.pose_ns <= self.stale_s * 1e9
        # Before the first period has passed there is nothing to measure yet.
        if self.controller.closed_loop and self.step_index > 0 and fresh == self.stale_warned:
            if fresh:
                self.get_logger().info("tip_pose is back: closed loop again")
            else:
                self.get_logger().warning(
                    f"no tip_pose in the last {self.stale_s} s: closed loop falls back to "
                    "open loop"
                )
            self.stale_warned = not fresh
        return self.pose_m if fresh else None

    def command(self, label: str, target: np.ndarray, now_ns: int) -> None:
        """Run one control step and publish its command and state."""
        measured = self.measured(now_ns)
        step = self.controller.step(target, measured)
        stamp = self.get_clock().now().to_msg()
        command = PressureCommand()
        command.header.stamp = stamp
        command.header.frame_id = "softarm_base"
        command.pressure_kpa = step.pressure_kpa.tolist()
        self.command_pub.publish(command)

        state = ControllerState()
        state.header = command.header
        state.step = self.step_index
        state.trajectory = label
        state.target = _point(step.target_m)
        state.predicted = _point(step.predicted_m)
        state.measured = _point(measured if measured is not None else np.full(3, math.nan))
        state.pressure_kpa = command.pressure_kpa
        state.closed_loop = step.closed_loop
        self.state_pub.publish(state)

        self.counts["projected"] += step.projected
        self.counts["closed_loop_steps"] += step.closed_loop
        if step.projected:
            self.get_logger().warning(
                f"step {self.step_index}: target {np.round(target, 4).tolist()} m is outside "
                "the workspace: projected into it"
            )
        if step.error:
            self.counts["model_errors"] += 1
            self.get_logger().error(f"step {self.step_index}: {step.error}")
        self.publish_diagnostics(step.error, measured, step.target_m)
        self.step_index += 1

    def publish_diagnostics(
        self, error: str, measured: np.ndarray | None, target: np.ndarray
    ) -> None:
        """Report the step on ``/diagnostics``."""
        level = ERROR if error else WARN if self.stale_warned else OK
        message = error or ("mocap stale: open loop" if self.stale_warned else "tracking")
        values: dict[str, object] = {
            "step": self.step_index,
            "closed_loop": self.controller.closed_loop,
            "bias_mm": np.round(self.controller.bias_m * 1000, 2).tolist(),
            **self.counts,
        }
        if measured is not None:
            values["last_error_mm"] = round(float(np.linalg.norm(measured - target)) * 1000, 2)
        self.diagnostics.publish(level, message, values)

    def publish_path(self, targets: list[np.ndarray]) -> None:
        """Publish the mapped path once (latched), for viewers and the bag."""
        path = Path()
        path.header.frame_id = "softarm_base"
        path.header.stamp = self.get_clock().now().to_msg()
        for target in targets:
            pose = PoseStamped()
            pose.header.frame_id = "softarm_base"
            pose.pose.position = _point(target)
            pose.pose.orientation.w = 1.0
            path.poses.append(pose)
        self.path_pub.publish(path)


def _point(xyz: np.ndarray) -> Point:
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def main(args: list[str] | None = None) -> int:
    """Run the node."""
    return run_node(IkController, args)


if __name__ == "__main__":
    sys.exit(main())
