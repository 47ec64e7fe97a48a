"""``ik_controller``: the inverse controller node, one pressure command every period.

Loads a model through the torch-free runtime, refuses one trained on another arm,
then follows the ``target`` topic or runs a named trajectory mapped into the
workspace the model was trained on. Commands go out at ``first + k * period_s`` on the
node's clock (simulated time honoured; in a lock-step simulation each command lets
the clock move one period on). What each step aims at, when it goes out and which
pose it uses is ``softarm_ik.control.loop``; the control itself is
``softarm_ik.control.controller``. The forearm's posture (``bodies/<base_body>``)
is judged against the model's reference by ``softarm_ik.control.posture``: beyond
``posture_warn_deg`` a warning, beyond ``posture_limit_deg`` ``posture_action``
(``hold``: no new command until the posture is back below the warning; ``vent``: call
``vent`` and end the run, exit code 2). The node declares, subscribes and publishes.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from geometry_msgs.msg import Point, PointStamped, PoseStamped
from nav_msgs.msg import Path
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from softarm_common.arm import arm_label, load_arm
from softarm_common.cdr import CdrError, header_and_doubles
from softarm_common.cli import EXIT_INTERRUPTED
from softarm_common.errors import ConfigError
from softarm_common.health import Health, Level
from softarm_common.periodic import ClockWatch
from softarm_common.ros import (
    COMMAND_QOS,
    POSE_QOS,
    STATE_QOS,
    Diagnostics,
    declare,
    log_severity,
    run_node,
)
from softarm_common.ros.gate import SubscriberGate
from softarm_ik.control import runtime
from softarm_ik.control.controller import (
    POLISH_REGRESS_M,
    RESTART_M,
    STANDING_POLISH_ITERATIONS,
    InverseController,
)
from softarm_ik.control.loop import ControlLoop, Finished, StepOutcome
from softarm_ik.control.plan import Plan
from softarm_ik.control.posture import PostureMonitor, PostureReading, PostureState
from softarm_ik.control.trajectories import LEAD_IN_STEPS, Workspace
from softarm_mocap.bodies import DEFAULT_BASE_BODY, topic_token
from softarm_msgs.msg import ControllerState, PressureCommand

#: Exit code of a run ended by the posture (``posture_action: vent``).
POSTURE_EXIT_CODE = 2
_POSTURE_PERIOD_S = 1.0

LATCHED_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


class IkController(Node):
    """Publishes ``pressure_command`` and ``controller_state`` once per period."""

    def __init__(self) -> None:
        super().__init__("ik_controller")
        model_path = declare(self, "model", "", "model file written by softarm_train")
        arm = declare(
            self,
            "arm",
            "",
            "the arm driven (description YAML or record JSON; bringup passes its top-level "
            "arm); the model must be of it; '' = the packaged arm.yaml",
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
        lead_in_steps = declare(
            self,
            "lead_in_steps",
            LEAD_IN_STEPS,
            "commands at the path's start before it is run",
            lo=0,
            hi=100,
        )
        period_s = declare(self, "period_s", 3.0, "seconds between commands", lo=0.05, hi=60.0)
        closed_loop = declare(
            self, "closed_loop", False, "correct commands with the measured tip_pose"
        )
        bias_gain = declare(
            self,
            "bias_gain",
            1.0,
            "closed loop: gain of the model-error estimate (1: the last measurement's error)",
            lo=0.01,
            hi=1.0,
        )
        refine_iterations = declare(
            self,
            "refine_iterations",
            5,
            "closed loop: Gauss-Newton iterations through F from the last command",
            lo=1,
            hi=50,
        )
        refine_damping = declare(
            self,
            "refine_damping",
            0.03,
            "closed loop: Gauss-Newton damping, relative to F's largest sensitivity",
            lo=0.0,
            hi=10.0,
        )
        null_space_gain = declare(
            self,
            "null_space_gain",
            0.5,
            "closed loop: pull toward G's answer, within the training commands' span, in "
            "pressures that do not move the tip",
            lo=0.0,
            hi=1.0,
        )
        polish_iterations = declare(
            self,
            "polish_iterations",
            5,
            "closed loop: iterations without the pull toward G while F puts the tip over 1 mm off",
            lo=0,
            hi=50,
        )
        standing_polish_iterations = declare(
            self,
            "standing_polish_iterations",
            STANDING_POLISH_ITERATIONS,
            "closed loop: polish_iterations while the target stands still (the lead-in, a "
            "held target)",
            lo=0,
            hi=50,
        )
        reference_bias_gain = declare(
            self,
            "reference_bias_gain",
            1.0,
            "closed loop: share of the model-error estimate G's reference is aimed off the "
            "target by (1: all of it)",
            lo=0.0,
            hi=1.0,
        )
        polish_regress_m = declare(
            self,
            "polish_regress_m",
            POLISH_REGRESS_M,
            "closed loop: a solve whose last polish iterate F puts this much further from the "
            "aim (m) than the best one before it sends that best one",
            lo=0.0,
            hi=1.0,
        )
        restart_m = declare(
            self,
            "restart_m",
            RESTART_M,
            "closed loop: a solve from the last command that F puts this far from the aim (m) "
            "is tried again from G's answer (0: never)",
            lo=0.0,
            hi=1.0,
        )
        move_gain_max = declare(
            self,
            "move_gain_max",
            1.0,
            "closed loop: largest factor by which each step's aim is shortened where the arm "
            "has been moving further than F predicts (1: off)",
            lo=1.0,
            hi=5.0,
        )
        span_radius_kpa = declare(
            self,
            "span_radius_kpa",
            0.0,
            "closed loop: farthest a command may leave the training commands' span (0: no bound)",
            lo=0.0,
            hi=1000.0,
        )
        stale_s = declare(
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

        base_body = declare(
            self,
            "base_body",
            DEFAULT_BASE_BODY,
            "mocap body on the forearm whose world pose (bodies/<name>) is the posture; "
            "'' = posture not watched",
        )
        warn_deg = declare(
            self,
            "posture_warn_deg",
            10.0,
            "posture further than this from the model's reference: warning, deg",
            lo=0.1,
            hi=90.0,
        )
        limit_deg = declare(
            self,
            "posture_limit_deg",
            20.0,
            "posture further than this from the model's reference: posture_action, deg",
            lo=0.2,
            hi=180.0,
        )
        self.posture_action = declare(
            self,
            "posture_action",
            "hold",
            "beyond posture_limit_deg: hold (no new command until back below the warning) "
            "or vent (call vent and end the run)",
            choices=("hold", "vent"),
        )

        if not model_path:
            raise ConfigError("parameter 'model' is empty: give the model file to run")
        self.model = runtime.load(model_path)
        arm_record = load_arm(arm)
        self.model.check_arm(arm_record)
        if not self.model.workspace:
            raise ConfigError(f"{model_path} records no workspace: retrain it with softarm_train")
        workspace = Workspace.from_dict(self.model.workspace)
        controller = InverseController(
            self.model,
            workspace,
            max_pressure_kpa=min(max_kpa, self.model.max_pressure_kpa),
            closed_loop=closed_loop,
            bias_gain=bias_gain,
            refine_damping=refine_damping,
            refine_iterations=refine_iterations,
            null_space_gain=null_space_gain,
            polish_iterations=polish_iterations,
            standing_polish_iterations=standing_polish_iterations,
            move_gain_max=move_gain_max,
            span_radius_kpa=span_radius_kpa or None,
            reference_bias_gain=reference_bias_gain,
            polish_regress_m=polish_regress_m,
            restart_m=restart_m or None,
        )
        plan = Plan.build(
            trajectory,
            workspace,
            n_steps=n_steps,
            loops=loops,
            fill=fill,
            lead_in_steps=lead_in_steps,
        )
        self.loop = ControlLoop(controller, plan, period_s, stale_s=stale_s)
        self.posture: PostureMonitor | None = None
        if base_body:
            self.posture = PostureMonitor(
                warn_deg, limit_deg, stale_s, reference=self.model.base_reference
            )

        self.command_pub = self.create_publisher(PressureCommand, "pressure_command", COMMAND_QOS)
        self.state_pub = self.create_publisher(ControllerState, "controller_state", STATE_QOS)
        self.path_pub = self.create_publisher(Path, "mapped_path", LATCHED_QOS)
        self.diagnostics = Diagnostics(self, hardware_id=model_path)
        # Raw: at the mocap's 360 Hz, building each message's Python objects would be
        # most of this node's work; the stamp and position are read from the bytes.
        self.create_subscription(
            PoseStamped,
            "tip_pose",
            self.on_pose,
            STATE_QOS if pose_reliable else POSE_QOS,
            raw=True,
        )
        self.create_subscription(PointStamped, "target", self.on_target, STATE_QOS)
        self.create_subscription(ClockMsg, "/clock", lambda _msg: self.tick(), 10)
        self.create_timer(0.05, self.tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_service(Trigger, "~/stop", self.on_stop)
        self.vent_client = self.create_client(Trigger, "vent")
        self.exit_code = 0
        self.venting = False
        # The system clock can be stepped under a real-arm run; simulated time has its own rate.
        simulated = bool(self.get_parameter("use_sim_time").value)
        self.clock_watch = None if simulated else ClockWatch()
        self.malformed_poses = 0
        if self.posture is not None:
            self.create_subscription(
                PoseStamped, "bodies/" + topic_token(base_body), self.on_base, POSE_QOS, raw=True
            )
            self.create_timer(
                _POSTURE_PERIOD_S,
                self.publish_posture,
                clock=Clock(clock_type=ClockType.STEADY_TIME),
            )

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
        self.finished = False
        mode = "closed loop" if closed_loop else "open loop"
        self.get_logger().info(
            f"model {model_path} (trained on arm {self.model.arm_label}; this arm is "
            f"{arm_label(arm_record)}), {mode}, following "
            f"{plan.describe()}, one command every {period_s} s"
        )
        self.describe_posture(base_body, warn_deg, limit_deg)
        if closed_loop and self.model.pressure_span is None:
            self.get_logger().warning(
                f"{model_path} records no span of its training commands (written before "
                "it was kept): the closed loop pulls toward G's answer wherever it lies, "
                "also where F was never fitted; retrain with softarm_train to keep it"
                + (
                    " (span_radius_kpa has no span to bound the commands by)"
                    if span_radius_kpa
                    else ""
                )
            )

    def start(self) -> None:
        """Publish the path (``run_node``, parameters passed): from here a stop is reported."""
        plan = self.loop.plan
        if not plan.follows_target:
            self.publish_path(plan.targets())

    def describe_posture(self, base_body: str, warn_deg: float, limit_deg: float) -> None:
        """Say at start what the posture is judged against (a missing reference at WARN)."""
        log = self.get_logger()
        reference = self.model.base_reference
        if self.posture is None:
            log.warning("base_body is '': the forearm's posture is not watched")
        elif reference is None:
            log.warning(
                f"the model records no base orientation (its campaign bags had no "
                f"bodies/{base_body}): the posture is judged against the base's orientation "
                "at the start of this run"
            )
        else:
            log.info(
                f"posture: bodies/{base_body} against the campaign's base orientation "
                f"(tilt {reference.tilt_deg:.1f} deg, {reference.samples} samples); warning "
                f"beyond {warn_deg} deg, {self.posture_action} beyond {limit_deg} deg"
            )

    def on_base(self, data: bytes) -> None:
        """Judge the forearm's posture on each base pose (acting at once beyond the limit)."""
        pose = self.read_pose(data, "base pose")
        if pose is None:
            return
        held = self.posture.blocked
        self.posture.on_base(pose[1][3:], self.get_clock().now().nanoseconds)
        self.judge_posture()
        if held and not self.posture.blocked:
            self.tick()  # the held step goes out now

    def judge_posture(self) -> PostureReading:
        """The posture now: log what changed, vent when asked to beyond the limit."""
        reading = self.posture.judge(self.get_clock().now().nanoseconds)
        log = self.get_logger()
        for event in self.posture.events:
            if reading.state is PostureState.LIMIT:
                action = (
                    "venting and ending the run"
                    if self.posture_action == "vent"
                    else "holding the last command until it is back below the warning"
                )
                log.error(f"{event}: {action}")
            elif reading.state is PostureState.OK:
                log.info(event)
            else:
                log.warning(event)
        if reading.state is PostureState.LIMIT and self.posture_action == "vent":
            self.vent(reading)
        return reading

    def publish_posture(self) -> None:
        """The posture on ``/diagnostics`` once a second (steady clock)."""
        if self.finished:
            return
        held = self.posture_action == "hold" and self.posture.blocked
        health = self.judge_posture().health(self.posture_action, held)
        name = self.get_fully_qualified_name() + "/posture"
        self.diagnostics.publish(health.level, health.message, health.values, name=name)

    def vent(self, reading: PostureReading) -> None:
        """Stop commanding, call the valves' ``vent`` and end the run with the reason."""
        if self.venting:
            return
        self.venting = True
        self.loop.stop()
        self.exit_code = POSTURE_EXIT_CODE
        reason = (
            f"forearm posture {reading.angle_deg:.1f} deg from the reference, beyond "
            f"posture_limit_deg {self.posture.limit_deg}: vented, run ended"
        )
        health = reading.health("vent")
        name = self.get_fully_qualified_name() + "/posture"
        self.diagnostics.publish(Level.ERROR, reason, health.values, name=name)
        if not self.vent_client.service_is_ready():
            self.get_logger().error(f"{reason}; but no vent service answers: vent by hand")
            self.finished = True
            return
        future = self.vent_client.call_async(Trigger.Request())
        future.add_done_callback(lambda done: self.vented(done.result(), reason))

    def vented(self, result: Trigger.Response | None, reason: str) -> None:
        """The valves answered the vent: say so, and end the node."""
        answer = result.message if result is not None else "no answer"
        self.get_logger().error(f"{reason} (vent service: {answer})")
        self.finished = True

    def on_pose(self, data: bytes) -> None:
        """Keep the latest measured tip position (a command may be waiting for it)."""
        received_ns = self.get_clock().now().nanoseconds
        # Before the pose is kept: the one kept so far arrived before a step, this one after.
        self.watch_clock(received_ns)
        pose = self.read_pose(data, "tip_pose")
        if pose is not None and self.loop.on_pose(np.array(pose[1][:3]), received_ns, pose[0]):
            self.tick()

    def read_pose(self, data: bytes, topic: str) -> tuple[int, tuple[float, ...]] | None:
        """Stamp (ns) and the 7 numbers of a raw ``PoseStamped``; None, said, if malformed."""
        try:
            return header_and_doubles(data, 7)
        except CdrError as error:
            self.malformed_poses += 1
            self.get_logger().error(
                f"{topic} dropped ({self.malformed_poses} malformed so far): {error}",
                throttle_duration_sec=10.0,
            )
            return None

    def on_target(self, msg: PointStamped) -> None:
        """Follow a target from the topic (ignored while a trajectory runs)."""
        self.loop.on_target(np.array([msg.point.x, msg.point.y, msg.point.z]))

    def on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Stop commanding for good (a task stopped: the valves vent next)."""
        already = self.loop.done
        self.loop.stop()
        self.finished = self.exit_when_done
        response.success = True
        response.message = "already stopped" if already else "stopped: no further command"
        self.get_logger().warning(f"stop requested: {response.message}")
        self.diagnostics.publish(Level.WARN, "stopped on request", {"stopped": True})
        return response

    def close(self) -> None:
        """Stopped by a signal before its trajectory ended: say so, and exit 130.

        A run that ends with its trajectory (``exit_when_done``) and exits 0 is taken
        for a whole run by whatever scores its bag.
        """
        stopped_early = not (self.finished or self.loop.done or self.loop.plan.follows_target)
        if self.exit_when_done and stopped_early and self.exit_code == 0:
            sent = self.loop.schedule.sent
            self.get_logger().warning(
                f"trajectory {self.loop.plan.name} interrupted after {sent} of "
                f"{self.loop.plan.length} steps"
            )
            self.exit_code = EXIT_INTERRUPTED

    def tick(self) -> None:
        """Publish the next command when it is due."""
        if self.loop.done or (self.posture is not None and self.posture.blocked):
            return  # ended, or held for the posture
        now_ns = self.get_clock().now().nanoseconds
        self.watch_clock(now_ns)
        if not self.loop.started:
            if now_ns == 0 or not self.listeners.check():
                return  # no clock yet, or nobody to command (or to record) yet
            if not self.loop.start(now_ns):
                return  # no target yet
        outcome = self.loop.tick(now_ns)
        if isinstance(outcome, Finished):
            name = self.loop.plan.name
            self.get_logger().info(f"trajectory {name} done: {outcome.steps} steps")
            self.finished = self.exit_when_done
        elif outcome is not None:
            self.publish_step(outcome)

    def watch_clock(self, now_ns: int) -> None:
        """On the system clock: move the run's times with a step of it, and say so."""
        if self.clock_watch is None or not (step_ns := self.clock_watch.step_ns(now_ns)):
            return
        self.loop.shift_clock(step_ns)
        self.get_logger().warning(
            f"the system clock stepped {step_ns / 1e9:+.3f} s ({self.clock_watch.steps} so "
            "far): the schedule moved with it, so no step is sent early, late or twice"
        )

    def publish_step(self, outcome: StepOutcome) -> None:
        """Publish one step's command and state, log what it says, report its health."""
        step = outcome.control
        stamp = self.get_clock().now().to_msg()
        command = PressureCommand()
        command.header.stamp = stamp
        command.header.frame_id = "softarm_base"
        command.pressure_kpa = step.pressure_kpa.tolist()
        self.command_pub.publish(command)

        measured = outcome.measured_m
        state = ControllerState()
        state.header = command.header
        state.step = outcome.step
        state.trajectory = outcome.label
        state.target = _point(step.target_m)
        state.predicted = _point(step.predicted_m)
        state.measured = _point(measured if measured is not None else np.full(3, math.nan))
        state.pressure_kpa = command.pressure_kpa
        state.closed_loop = step.closed_loop
        state.mode = "closed" if self.loop.controller.closed_loop else "open"
        self.state_pub.publish(state)

        for notice in outcome.notices:
            log_severity(self, notice.severity, notice.text)
        health = outcome.health
        if self.posture is not None:
            health = _with_posture(health, self.posture.reading)
        values = health.values
        if self.malformed_poses:
            values = {**values, "malformed poses": self.malformed_poses}
        self.diagnostics.publish(health.level, health.message, values)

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


def _with_posture(health: Health, reading: PostureReading) -> Health:
    """A step's health with the posture's values, and its level when that is worse."""
    message = health.message
    if reading.level > health.level:
        message = f"{message}; {reading.state.value}"
    return Health(max(health.level, reading.level), message, {**health.values, **reading.values()})


def _point(xyz: np.ndarray) -> Point:
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def main(args: list[str] | None = None) -> int:
    """Run the node."""
    return run_node(IkController, args, executor="events")


if __name__ == "__main__":
    sys.exit(main())
