"""``task_node``: runs a task file through ``ik_controller``'s ``target`` topic.

Each ``controller_state`` is one period of the controller's quasi-static cadence; the
step machine (``softarm_ik.tasks.machine``) decides from it which target to publish,
when a step's dwell is over and which effector action to ask of the ``effector``
service (std_srvs/SetBool, true = grip). Bodies come from ``bodies/<name>`` (world
poses, put into ``softarm_base`` with the base body's fresh pose or a fixed
transform; a pose already in ``softarm_base`` is taken as it is).

With ``watch_valves``, until a ``valve_state`` has shown the valves enabled and OK, one
that shows them vented holds the task where it is (on the real arm a person enables them
after the bringup), with a WARN and on ``/diagnostics``; in lock-step simulation the
first state comes only with the first command, which the first target brings. Once they
were enabled, a fault (the valves vented,
the controller silent or in error, the tip or a body lost
too long, the effector refusing) or Ctrl-C stops the task: the effector rule first
(``on_stop: release`` releases a grip), then the controller stops commanding
(``ik_controller/stop``), then the valves vent (``vent``); the reason is logged at
ERROR, shown on ``/diagnostics`` and written at the top of the report.
"""

from __future__ import annotations

import sys
import time
from datetime import datetime
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped, PoseStamped
from rclpy.client import Client
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_srvs.srv import SetBool, Trigger

from softarm_common.cli import EXIT_INTERRUPTED
from softarm_common.errors import ConfigError
from softarm_common.health import Level
from softarm_common.ros import POSE_QOS, STATE_QOS, Diagnostics, declare, log_severity, run_node
from softarm_common.ros.gate import SubscriberGate
from softarm_ik.control.loop import Notice
from softarm_ik.control.modelfile import read_model_file
from softarm_ik.control.trajectories import Workspace
from softarm_ik.tasks.follow import FollowFilter
from softarm_ik.tasks.machine import TaskRun
from softarm_ik.tasks.report import summary_line, write_report
from softarm_ik.tasks.taskfile import find_task, load_task, packaged_tasks
from softarm_mocap.base_params import declare_base
from softarm_mocap.frames import Pose
from softarm_msgs.msg import ControllerState, ValveState

_FRAME = "softarm_base"
#: Longest wait for each service call of the stop sequence, s.
_STOP_CALL_S = 3.0


class TaskNode(Node):
    """Publishes ``target``, calls ``effector``; on a fault stops the controller and vents."""

    def __init__(self) -> None:
        super().__init__("task_node")
        task_name = declare(
            self, "task", "", "task file (YAML), or the name of one in softarm_ik's config/tasks"
        )
        model_path = declare(
            self, "model", "", "the controller's model file: its workspace bounds every target"
        )
        max_step_m = declare(
            self, "max_step_m", 0.01, "follow: longest target move per period, m", lo=1e-4, hi=0.2
        )
        dead_band_m = declare(
            self,
            "dead_band_m",
            0.002,
            "follow: body moves below this leave the target where it is, m",
            lo=0.0,
            hi=0.1,
        )
        self.body_timeout_s = declare(
            self,
            "body_timeout_s",
            1.0,
            "a body pose older than this (node clock) is lost, s",
            lo=0.01,
            hi=600.0,
        )
        body_wait_periods = declare(
            self,
            "body_wait_periods",
            5,
            "periods a step holds for a lost or missing body before the task stops",
            lo=0,
            hi=1000,
        )
        tip_lost_periods = declare(
            self,
            "tip_lost_periods",
            3,
            "consecutive periods without a measured tip before the task stops (0: never)",
            lo=0,
            hi=1000,
        )
        self.controller_timeout_s = declare(
            self,
            "controller_timeout_s",
            15.0,
            "no controller_state for this long (steady clock) once running: the task stops, s",
            lo=0.5,
            hi=600.0,
        )
        self.effector_timeout_s = declare(
            self,
            "effector_timeout_s",
            5.0,
            "longest wait for the effector service to appear and answer, s",
            lo=0.1,
            hi=120.0,
        )
        base_body, self.fixed_base = declare_base(self)
        self.watch_valves = declare(
            self,
            "watch_valves",
            True,
            "start once valve_state shows the valves enabled; stop the task when they vent",
        )
        #: Until the valves were first enabled: why the task holds ("": it does not).
        self.valves_waiting = ""
        self.valves_enabled_once = not self.watch_valves
        self._valves_said = ""
        report_dir = declare(self, "report_dir", "out/tasks", "folder of the run's report")
        self.exit_when_done = declare(self, "exit_when_done", True, "end the node after the task")

        if not model_path:
            raise ConfigError("parameter 'model' is empty: give the controller's model file")
        _, meta = read_model_file(model_path)
        if not meta.get("workspace"):
            raise ConfigError(f"{model_path} records no workspace: retrain it with softarm_train")
        workspace = Workspace.from_dict(meta["workspace"])
        self.task = load_task(find_task(task_name, packaged_tasks()))
        follow = FollowFilter(workspace, max_step_m=max_step_m, dead_band_m=dead_band_m)
        self.run = TaskRun(
            self.task,
            workspace,
            follow,
            body_wait_periods=body_wait_periods,
            tip_lost_periods=tip_lost_periods,
        )
        self.base_body = base_body
        #: name -> (pose, frame_id, received ns on the node clock)
        self.bodies: dict[str, tuple[Pose, str, int]] = {}
        for name in {*self.task.bodies, *([base_body] if base_body else [])}:
            self.create_subscription(
                PoseStamped, f"bodies/{name}", lambda msg, n=name: self.on_body(n, msg), POSE_QOS
            )
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        self.report_path = Path(report_dir) / f"{self.task.name}-{stamp}.md"

        self.target_pub = self.create_publisher(PointStamped, "target", STATE_QOS)
        self.create_subscription(ControllerState, "controller_state", self.on_state, STATE_QOS)
        self.create_subscription(ValveState, "valve_state", self.on_valves, STATE_QOS)
        self.create_subscription(DiagnosticArray, "/diagnostics", self.on_diagnostics, 10)
        self.effector = self.create_client(SetBool, "effector")
        self.controller_stop = self.create_client(Trigger, "ik_controller/stop")
        self.vent = self.create_client(Trigger, "vent")
        self.diagnostics = Diagnostics(self, hardware_id=self.task.source)
        self.listeners = SubscriberGate(self, {"target": 1})
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.1, self.tick, clock=steady)
        self.create_timer(1.0, self.publish_health, clock=steady)
        self.notes: list[str] = []
        self.last_state_s: float | None = None
        self.action_since: float | None = None
        self.action_future = None
        self.finished = False
        self.exit_code = 0

    def start(self) -> None:
        """Begin the task (``run_node``, parameters passed): from here a stop vents."""
        self.say(self.run.start(self.resolve))
        self.get_logger().info(
            f"task {self.task.name} from {self.task.source}: {len(self.task.steps)} steps, "
            f"effector rule on stop: {self.task.on_stop}"
        )

    # ----- inputs
    def on_body(self, name: str, msg: PoseStamped) -> None:
        """Keep a body's latest pose and when it arrived."""
        p, q = msg.pose.position, msg.pose.orientation
        pose = Pose.of([p.x, p.y, p.z], [q.x, q.y, q.z, q.w])
        self.bodies[name] = (pose, msg.header.frame_id, self.get_clock().now().nanoseconds)

    def resolve(self, name: str) -> np.ndarray | None:
        """A body's position in ``softarm_base``, or None when it (or the base) is lost."""
        body = self._fresh(name)
        if body is None:
            return None
        pose, frame = body
        if frame == _FRAME:
            return pose.position
        if self.base_body:
            base = self._fresh(self.base_body)
            if base is None:
                return None
            base_pose = base[0]
        else:
            base_pose = self.fixed_base
        return base_pose.inverse().transform(pose.position)

    def _fresh(self, name: str) -> tuple[Pose, str] | None:
        entry = self.bodies.get(name)
        if entry is None:
            return None
        age_ns = self.get_clock().now().nanoseconds - entry[2]
        return (entry[0], entry[1]) if age_ns <= self.body_timeout_s * 1e9 else None

    def on_state(self, msg: ControllerState) -> None:
        """One controller period: step the machine, publish its target."""
        self.last_state_s = time.monotonic()
        if self.holding_for_valves():
            return  # no period counts toward a step while the valves are vented
        target = np.array([msg.target.x, msg.target.y, msg.target.z])
        measured = np.array([msg.measured.x, msg.measured.y, msg.measured.z])
        self.say(self.run.on_state(target, measured, self.resolve))
        self.after_step()

    def on_valves(self, msg: ValveState) -> None:
        """Until the valves were first enabled, hold the task; after, a vent stops it."""
        if not self.watch_valves:
            return
        ready = msg.enabled and msg.status == ValveState.OK
        if ready:
            if not self.valves_enabled_once:
                self.get_logger().info("valve_state: the valves are enabled")
            self.valves_enabled_once, self.valves_waiting = True, ""
        elif not self.valves_enabled_once:
            state = "enabled" if msg.enabled else "vented"
            self.valves_waiting = (
                f"valves {state} (status {msg.status}: {msg.detail or 'no detail'})"
            )
        elif self.last_state_s is not None and not self.run.finished:
            self.fault(f"valves vented (status {msg.status}: {msg.detail or 'no detail'})")

    def holding_for_valves(self) -> bool:
        """Whether the valves, not yet enabled, hold the task (said once per reason)."""
        if not self.valves_waiting:
            return False
        if self.valves_waiting != self._valves_said:
            self._valves_said = self.valves_waiting
            # A warning like the machine's: logged, and in the report's notes.
            self.say(
                [
                    Notice(
                        "warning",
                        f"waiting for the valves before the task goes on: "
                        f"{self.valves_waiting}; enable them (softarm valves enable)",
                    )
                ]
            )
        return True

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        """The controller reports an error (a model failure): stop."""
        for status in msg.status:
            failed = status.level == DiagnosticStatus.ERROR and not self.run.finished
            if failed and status.name.endswith("ik_controller"):
                self.fault(f"ik_controller in error: {status.message}")

    # ----- the run
    def tick(self) -> None:
        """Publish the first target once the controller listens; watch the effector and time."""
        if self.finished:
            return
        if self.last_state_s is None:
            if self.holding_for_valves():
                return
            if self.run.retry_start(self.resolve) and self.listeners.check():
                self.publish_target()
            return
        if time.monotonic() - self.last_state_s > self.controller_timeout_s:
            self.fault(f"no controller_state for {self.controller_timeout_s} s")
            return
        self.effector_tick()

    def effector_tick(self) -> None:
        """Ask the effector for the step's action; time out if it does not answer."""
        action = self.run.pending_action
        if not action or self.run.finished:
            return
        now = time.monotonic()
        if self.action_since is None:
            self.action_since = now
        if self.action_future is None and self.effector.service_is_ready():
            request = SetBool.Request(data=action == "grip")
            self.action_future = self.effector.call_async(request)
            self.action_future.add_done_callback(self.on_effector)
        elif now - self.action_since > self.effector_timeout_s:
            where = "did not answer" if self.action_future else "is not available"
            self.fault(f"effector service {where} within {self.effector_timeout_s} s ({action})")

    def on_effector(self, future) -> None:
        """The effector answered the pending action."""
        self.action_future = None
        self.action_since = None
        if self.run.finished:
            return
        response = future.result()
        self.say(self.run.action_done(response.success, response.message, self.resolve))
        self.after_step()

    def after_step(self) -> None:
        """Publish the target, and end the node when the task is over."""
        if self.run.finished:
            if self.run.stop_request is not None:
                self.exit_code = 1
            self.finished = self.exit_when_done or self.run.stop_request is not None
            if self.run.stop_request is None:
                self.finish()
            return
        self.publish_target()

    def publish_target(self) -> None:
        """Publish the machine's target (the controller takes the latest)."""
        target = self.run.target_m
        if target is None:
            return
        msg = PointStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = _FRAME
        msg.point.x, msg.point.y, msg.point.z = (float(v) for v in target)
        self.target_pub.publish(msg)

    def fault(self, reason: str) -> None:
        """Stop the task for ``reason``; the stop sequence runs as the node closes."""
        self.say(self.run.fault(reason))
        self.exit_code = 1
        self.finished = True

    def say(self, notices: list[Notice]) -> None:
        """Log the machine's notices; warnings and errors go into the report too."""
        for notice in notices:
            log_severity(self, notice.severity, notice.text)
            if notice.severity != "info":
                self.notes.append(notice.text)
        if any(n.severity != "info" for n in notices):
            # At once, not at the next 1-s report: a lost body may stop the task sooner.
            self.publish_health()

    def publish_health(self) -> None:
        """The run on ``/diagnostics``: the step, its phase, the last error."""
        run = self.run
        if run.stop_request is not None:
            level, message = Level.ERROR, f"stopped: {run.stop_request.reason}"
        elif run.phase == "done":
            level, message = Level.OK, "task done"
        elif self.valves_waiting:
            level, message = Level.WARN, f"waiting for the valves: {self.valves_waiting}"
        elif run.step.follow and run.follow.lost:
            level, message = Level.WARN, f"body {run.step.follow} lost: holding the target"
        elif run.phase == "waiting":
            level, message = Level.WARN, f"waiting for body {run.step.body or '?'}"
        else:
            level, message = Level.OK, f"step {run.index + 1}: {run.phase}"
        values: dict[str, object] = {"task": run.task.name, "phase": run.phase}
        if run.results:
            result = run.result
            values.update(
                step=run.index + 1,
                step_name=result.step.name,
                periods=f"{result.periods}/{result.step.dwell}",
                last_error_mm=round(result.error_mm, 1),
            )
        self.diagnostics.publish(level, message, values)

    def finish(self) -> None:
        """Write the report of a run that ended (done or stopped) and log its summary."""
        path = write_report(self.run, self.notes, self.report_path)
        line = summary_line(self.run)
        if self.run.stop_request:
            self.get_logger().error(f"{line}; report {path}")
        else:
            self.get_logger().info(f"{line}; report {path}")
        self.publish_health()

    def close(self) -> None:
        """Stop safely if the task did not end: effector rule, controller stop, vent."""
        if self.run.phase != "done":
            # Decided now: the calls below spin the executor, and a callback they let run
            # (a step that ends, seeing the stop) must not turn a signal into a fault.
            interrupted = self.exit_code == 0
            stop = self.run.stop("stopped on request (SIGINT or SIGTERM)")
            if stop.release_effector:
                self._call(self.effector, SetBool.Request(data=False), "effector release")
            self._call(self.controller_stop, Trigger.Request(), "ik_controller stop")
            self._call(self.vent, Trigger.Request(), "vent")
            self.get_logger().error(f"task {self.task.name} stopped: {stop.reason}")
            self.finish()
            if interrupted:  # a signal, not a fault, ended the task
                self.exit_code = EXIT_INTERRUPTED

    def _call(self, client: Client, request: object, what: str) -> None:
        """Call a service while closing (nothing else spins); say when it fails."""
        executor = self.executor
        if executor is None or not client.wait_for_service(timeout_sec=_STOP_CALL_S):
            self._note_error(f"{what}: service {client.srv_name} not available")
            return
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=_STOP_CALL_S)
        response = future.result() if future.done() else None
        if response is None or not response.success:
            reason = response.message if response is not None else "no answer"
            self._note_error(f"{what} failed: {reason}")
        else:
            self.get_logger().warning(f"{what}: {response.message}")
            self.notes.append(f"{what}: {response.message}")

    def _note_error(self, text: str) -> None:
        self.get_logger().error(text)
        self.notes.append(text)


def main(args: list[str] | None = None) -> int:
    """Run the node."""
    return run_node(TaskNode, args)


if __name__ == "__main__":
    sys.exit(main())
