"""``collector``: run the paper's data collection campaign, and know which frames happened.

One frame every ``period_s`` of the node clock: frame ``k`` of the seeded schedule
(``softarm_ik.data.campaign``) goes out on ``pressure_command`` at the next slot,
``first_time + i * period_s`` (contract 2 of lock-step: in lock-step with
``fake_hardware`` every command starts the next simulated period).

Frame 0 waits until ``min_subscribers`` subscribe to ``pressure_command``, the node
named ``recorder`` subscribes to every campaign topic (``pressure_command``,
``valve_state``, ``tip_pose``) and, with ``wait_for_data``, the valves are enabled and
poses arrive; the waiting line says for what.

The node watches ``valve_state`` and ``tip_pose`` and judges every frame by the
dataset's rules (``softarm_ik.data.validity``); the bookkeeping, pause reasons and redo
list are ``softarm_ik.data.progress``. On a vent, a device error, a silent bridge,
stale mocap or a recorder that no longer records the campaign topics it stops sending,
logs one WARN/ERROR line with the reason and since when, reports it on
``/diagnostics`` and waits for the rig (``softarm valves enable`` on the
real arm; with ``auto_enable`` it enables the valves itself: simulation only), then
redoes the frames that did not happen, from the same schedule. ``on_fault: stop``, more
than ``max_pause_s`` paused, or ``max_attempts`` failures of one frame end the campaign
with exit code 2 and the reason. The campaign report (JSON) goes out on
``campaign_report`` (transient local, so the recorder keeps it) at every change and at
the end, and is logged; a stopped campaign's report says why (``stopped_reason``). The
end's status goes out on ``/diagnostics`` at once, before the node exits (``stopped:
<why>`` at ERROR, ``interrupted`` at WARN, ``complete``). Resume an interrupted campaign
with ``start_frame`` and ``redo_frames`` (the report's ``resume``).
"""

from __future__ import annotations

import json
import math
import time
import uuid

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import SetBool

from softarm_common.arm import arm_label, description_of, load_arm
from softarm_common.cdr import CdrError, header_and_doubles, valve_state
from softarm_common.cli import EXIT_ERROR, EXIT_INTERRUPTED
from softarm_common.periodic import ClockWatch, PeriodicSchedule
from softarm_common.ros import (
    COMMAND_QOS,
    POSE_QOS,
    STATE_QOS,
    Diagnostics,
    declare,
    run_node,
    wait_delivered,
)
from softarm_common.ros.diagnostics import ERROR, OK, STALE, WARN
from softarm_common.ros.gate import SETTLE_S
from softarm_ik.data.campaign import MODES, CollectionConfig, Schedule
from softarm_ik.data.progress import (
    Campaign,
    CampaignStoppedError,
    Evidence,
    HealthLimits,
    Problem,
    StateSample,
    assess,
)
from softarm_ik.data.validity import FrameRules, Verdict
from softarm_msgs.msg import PressureCommand, ValveState

#: How often the node looks at its clock (wall time), s.
_POLL_S = 0.002
#: A problem must last this long (wall) with the clock moving, or ``_HELD_S`` with the
#: clock held, before it pauses the campaign: in lock-step the messages of a period may
#: arrive a moment after the clock tick that ends it, later on a busy machine.
_CONFIRM_S = 0.05
#: Wall seconds between progress lines, between "waiting for" repeats, between enables.
_PROGRESS_S = 10.0
_WAITING_S = 30.0
_ENABLE_EVERY_S = 1.0
#: A simulated clock that has not moved for this long (wall) is held (lock-step).
_HELD_S = 1.0
#: Wall seconds between looks at whether the recorder still records (the ROS graph).
_RECORDER_CHECK_S = 0.1
_LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
_REPORT_QOS = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
_NS = 1_000_000_000


class Collector(Node):
    """Publishes frames ``start_frame`` to ``n_frames - 1`` and redoes the ones that failed."""

    def __init__(self) -> None:
        super().__init__("collector")
        period = declare(
            self,
            "period_s",
            CollectionConfig.period_s,
            "time between frames, s",
            lo=0.01,
            hi=3600.0,
        )
        self.n_frames = declare(self, "n_frames", 13000, "frames in the campaign", lo=1, hi=10**7)
        self.start_frame = declare(
            self, "start_frame", 0, "first frame to publish (resume)", lo=0, hi=10**7
        )
        redo = declare(
            self,
            "redo_frames",
            Parameter.Type.INTEGER_ARRAY,
            "frames before start_frame to do first (resume: the report's redo_frames)",
        )
        seed = declare(self, "seed", 0, "seed of the schedule", lo=0, hi=2**31 - 1)
        total = declare(
            self,
            "total_kpa",
            CollectionConfig.total_kpa,
            "sum of each target's three pressures, kPa",
            lo=0.0,
            hi=750.0,
        )
        mode = declare(
            self, "mode", CollectionConfig.mode, "how segment 2 gets its target", choices=MODES
        )
        noise = declare(
            self,
            "noise_kpa",
            CollectionConfig.noise_kpa,
            "zero-mean noise per channel, kPa",
            lo=0.0,
            hi=250.0,
        )
        interp = declare(
            self,
            "interp_frames",
            CollectionConfig.interp_frames,
            "interpolated frames between targets",
            lo=0,
            hi=10000,
        )
        limit = declare(
            self,
            "max_pressure_kpa",
            250.0,
            "commands are clipped to [0, this], kPa",
            lo=1.0,
            hi=250.0,
        )
        self.min_subscribers = declare(
            self,
            "min_subscribers",
            1,
            "matched subscriptions needed before the first command (the valves, a recorder)",
            lo=0,
            hi=100,
        )
        self.recorder = declare(
            self,
            "recorder",
            "recorder",
            "node name of the recorder that must record every campaign topic before frame 0 "
            "(empty: none)",
        )
        self.wait_for_data = declare(
            self,
            "wait_for_data",
            True,
            "before frame 0 wait for valves enabled and poses arriving (false in lock-step: "
            "nothing moves before the first command)",
        )
        self.watch_valves = declare(
            self,
            "watch_valves",
            True,
            "judge frames by valve_state and pause when the valves are not following",
        )
        self.watch_pose = declare(
            self, "watch_pose", True, "judge frames by tip_pose and pause when mocap is stale"
        )
        defaults = FrameRules()
        self.rules = FrameRules(
            settle_s=declare(
                self,
                "settle_s",
                defaults.settle_s,
                "valves must follow from this long after a command to the frame's end, s",
                lo=0.0,
                hi=3600.0,
            ),
            tolerance_kpa=declare(
                self,
                "tolerance_kpa",
                defaults.tolerance_kpa,
                "largest applied-vs-commanded and measured-vs-applied error, kPa",
                lo=0.0,
                hi=250.0,
            ),
            max_pose_age_s=declare(
                self,
                "max_pose_age_s",
                defaults.max_pose_age_s,
                "oldest a frame's end pose may be at its end, s",
                lo=0.0,
                hi=3600.0,
            ),
            max_state_gap_s=declare(
                self,
                "state_timeout_s",
                defaults.max_state_gap_s,
                "no valve_state for this long (node clock): the bridge is silent (pause; "
                "a frame with such a gap did not happen), s",
                lo=0.01,
                hi=3600.0,
            ),
        )
        self.limits = HealthLimits(
            state_timeout_s=self.rules.max_state_gap_s,
            pose_timeout_s=declare(
                self,
                "pose_timeout_s",
                1.0,
                "no tip pose for this long (node clock): mocap is stale, pause",
                lo=0.01,
                hi=3600.0,
            ),
        )
        max_attempts = declare(
            self,
            "max_attempts",
            3,
            "a frame that fails this many times ends the campaign",
            lo=1,
            hi=1000,
        )
        self.on_fault = declare(
            self,
            "on_fault",
            "pause",
            "on a fault: pause until the rig is back, or stop (exit 2)",
            choices=("pause", "stop"),
        )
        self.max_pause_s = declare(
            self,
            "max_pause_s",
            0.0,
            "a pause longer than this (wall time) ends the campaign, s (0: wait for ever)",
            lo=0.0,
            hi=1e7,
        )
        self.auto_enable = declare(
            self,
            "auto_enable",
            False,
            "while paused, enable the valves itself once the cause is gone (simulation only: "
            "on the real arm a person enables)",
        )
        self.evidence_wait_s = declare(
            self,
            "evidence_wait_s",
            0.5,
            "wall time to wait after a frame's end for its last valve_state and pose, s",
            lo=0.0,
            hi=60.0,
        )
        self.frame_id = declare(self, "frame_id", "softarm_base", "header frame_id")
        arm = load_arm(
            declare(
                self,
                "arm",
                "",
                "the arm (description YAML or record JSON; bringup passes its top-level arm); "
                "its max_pressure_kpa caps the commands; '' = the packaged arm.yaml",
            )
        )
        limit = min(limit, description_of(arm).max_pressure_kpa)
        config = CollectionConfig(
            total_kpa=total,
            mode=mode,
            noise_kpa=noise,
            interp_frames=interp,
            max_pressure_kpa=limit,
            period_s=period,
        )
        self.schedule = Schedule(config, seed)
        self.period_ns = round(period * _NS)
        self.campaign = Campaign(
            self.start_frame,
            self.n_frames,
            self.period_ns,
            rules=self.rules,
            redo=list(redo or []),
            max_attempts=max_attempts,
            evidence_wait_s=self.evidence_wait_s,
            run=uuid.uuid4().hex,
            collection={**config.to_dict(), "seed": seed},
        )
        self.evidence = Evidence()
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        # The system clock can be stepped under a real-arm campaign; simulated time has its
        # own rate.
        self._clock_watch = None if self.sim_time else ClockWatch()
        self.publisher = self.create_publisher(PressureCommand, "pressure_command", COMMAND_QOS)
        self.report_pub = self.create_publisher(String, "campaign_report", _REPORT_QOS)
        self.diagnostics = Diagnostics(self)
        #: Messages dropped as too short for their type, by topic.
        self.malformed: dict[str, int] = {}
        if self.watch_valves:
            self.create_subscription(
                ValveState, "valve_state", self._on_state, STATE_QOS, raw=True
            )
        if self.watch_pose:
            # Reliable or best effort, whatever the mocap offers (a sensor-data reader
            # matches both); raw, its stamp and pose read from the bytes.
            self.create_subscription(PoseStamped, "tip_pose", self._on_pose, POSE_QOS, raw=True)
        if self.recorder:
            self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        #: The recorder's last status that was not OK ("": none): why it went, if it did.
        self._recorder_said = ""
        #: The recorder said ERROR (its bag is finished, or its writer failed): it records
        #: nothing more, though the graph may show its subscriptions a while longer.
        self._recorder_ended = False
        self.enable_client = self.create_client(SetBool, "enable")
        self.slots: PeriodicSchedule | None = None
        self.finished = self.campaign.finished
        self.exit_code = 0
        #: How the campaign ended (``_end``): complete, stopped, interrupted; "" until then.
        self._outcome = ""
        self._watch_since_ns = 0
        self._gate_ok_wall: float | None = None
        self._waiting: tuple[str, ...] = ()
        self._waiting_logged = 0.0
        self._suspect_wall: float | None = None
        self._suspect_ns = 0
        #: The campaign topics the recorder was missing at the last look, and the node
        #: time of the last look that found it recording them all.
        self._unrecorded: list[str] = []
        self._recorded_ns = 0
        self._recorder_checked_wall = 0.0
        self._paused_wall: float | None = None
        self._enable_wall = 0.0
        self._clock_seen = (0, time.monotonic())
        self._wall_start = 0.0
        self._arm_start_ns = 0
        self._last_log = 0.0
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(_POLL_S, self._tick, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self._summary = (
            f"campaign: frames {self.start_frame} to {self.n_frames - 1}"
            + (f" after redoing {self.campaign.redo}" if self.campaign.redo else "")
            + f", one every {period} s ({'sim' if self.sim_time else 'system'} time), seed "
            f"{seed}, {config}, arm {arm_label(arm)}; watching {self._watched() or 'nothing'}, "
            f"on a fault: {self.on_fault}"
            + (", enabling the valves itself" if self.auto_enable else "")
        )

    def start(self) -> None:
        """Begin the campaign (``run_node``, parameters passed): from here a stop reports."""
        self.get_logger().info(self._summary)

    # ----- inputs
    def _on_state(self, data: bytes) -> None:
        try:
            state = valve_state(data)
        except CdrError as error:
            self._malformed("valve_state", error)
            return
        self.evidence.add_state(
            StateSample(
                state.stamp_ns,
                state.enabled,
                state.status,
                state.detail,
                state.commanded_kpa,
                state.measured_kpa,
            )
        )

    def _on_pose(self, data: bytes) -> None:
        try:
            stamp_ns, values = header_and_doubles(data, 7)
        except CdrError as error:
            self._malformed("tip_pose", error)
            return
        if all(math.isfinite(v) for v in values) and any(abs(v) > 1e-6 for v in values[3:]):
            self.evidence.add_pose(stamp_ns)

    def _malformed(self, topic: str, error: CdrError) -> None:
        """A message too short for its type: no evidence, so its frame is judged without it."""
        self.malformed[topic] = self.malformed.get(topic, 0) + 1
        self.get_logger().error(
            f"{topic} dropped ({self.malformed[topic]} malformed so far): {error}",
            throttle_duration_sec=10.0,
        )

    # ----- the loop
    def _tick(self) -> None:
        if self.finished:
            return
        now = self.get_clock().now().nanoseconds
        wall = time.monotonic()
        if now != self._clock_seen[0]:
            self._clock_seen = (now, wall)
        step = 0 if self._clock_watch is None else self._clock_watch.step_ns(now)
        if step and self.slots is not None:
            self._stop(
                f"the system clock stepped {step / _NS:+.3f} s at arm time {now / _NS:.3f} s: "
                "the stamps in the bag no longer follow one time line, so no frame around "
                "the step can be judged; resume into a new bag (and let NTP slew, not step, "
                "during a campaign)",
                now,
                wall,
            )
            return
        if self.slots is None:
            if self.sim_time and now == 0:
                return
            if not self._gate(now, wall):
                return
            self._start(now, wall)
        else:
            self._watch_recorder(now, wall)
        try:
            self._judge(now, wall)
        except CampaignStoppedError as error:
            self._stop(str(error), now, wall)
            return
        problems = self._problems(now)
        if not problems:
            self._suspect_wall = None
        elif not self._pause_on(problems, now, wall):
            return
        if self.campaign.is_paused and not self._resume(problems, now, wall):
            return
        if self.campaign.finished:
            self._finish(now, wall)
            return
        frame = self.campaign.next_frame()
        if frame is None or self.slots.due(now) is None:
            return
        self._send(frame)

    def _start(self, now: int, wall: float) -> None:
        ready = [f"{self.min_subscribers} subscribers on pressure_command"]
        if self.recorder:
            ready.append(f"recorder {self.recorder!r} recording the campaign topics")
        if self.wait_for_data and self._watched():
            ready.append(f"fresh {self._watched()}, valves enabled")
        self.get_logger().info(
            f"frame {self.campaign.next_frame()} goes out at arm time {now / _NS:.3f} s: "
            + "; ".join(ready)
        )
        self.slots = PeriodicSchedule(self.period_ns)
        self.slots.start(now)
        self._watch_since_ns = now
        # The gate has just seen the recorder record every campaign topic.
        self._recorded_ns, self._recorder_checked_wall = now, wall
        self._wall_start, self._arm_start_ns = wall, now
        self._publish_report("running", now, wall)

    def _send(self, frame: int) -> None:
        message = PressureCommand()
        stamp = self.get_clock().now()
        message.header.stamp = stamp.to_msg()
        message.header.frame_id = self.frame_id
        command = self.schedule.frame(frame)
        message.pressure_kpa = command.tolist()
        self.publisher.publish(message)
        self.campaign.begin(frame, stamp.nanoseconds, command)
        self.slots.advance()
        if not (self.watch_valves or self.watch_pose):
            self._progress(frame, force=len(self.campaign.attempts) == 1)

    def _judge(self, now: int, wall: float) -> None:
        """Resolve every attempt whose evidence is in; raises CampaignStoppedError."""
        watched = self.watch_valves or self.watch_pose
        judgeable = self.campaign.judgeable(
            now, wall, self.evidence, valves=self.watch_valves, pose=self.watch_pose
        )
        for attempt in judgeable:
            verdict = (
                self.evidence.judge(
                    self.rules,
                    attempt,
                    self.period_ns,
                    valves=self.watch_valves,
                    pose=self.watch_pose,
                )
                if watched
                else None
            )
            if verdict is None and self._unrecorded and attempt.end_ns > self._recorded_ns:
                # It happened, but its end reached no bag: the dataset could not keep it.
                verdict = Verdict(
                    "not_recorded",
                    f"recorder {self.recorder!r} not recording {', '.join(self._unrecorded)} "
                    f"since arm time {self._recorded_ns / _NS:.3f} s",
                )
            self.campaign.resolve(attempt, verdict)
            if verdict is None:
                if watched:
                    self._progress(attempt.frame, force=len(self.campaign.done) == 1)
                continue
            self.get_logger().warning(
                f"frame {attempt.frame} (attempt {attempt.number}, commanded at "
                f"{attempt.start_ns / _NS:.3f} s) did not happen: {verdict.reason}: "
                f"{verdict.detail}; it will be redone"
            )
            self._publish_report("running", now, wall)
        settling = self.campaign.settling
        oldest = settling[0].start_ns if settling else now
        self.evidence.forget_before(oldest - self.period_ns)

    # ----- faults
    def _problems(self, now: int) -> list[Problem]:
        problems = assess(
            now,
            self.limits,
            self.evidence.last_state,
            self.evidence.last_pose_ns,
            self._watch_since_ns,
            watch_valves=self.watch_valves,
            watch_pose=self.watch_pose,
        )
        if self._unrecorded:
            said = f" (its last status: {self._recorder_said})" if self._recorder_said else ""
            problems.append(
                Problem(
                    "recorder_lost",
                    f"recorder {self.recorder!r} not recording {', '.join(self._unrecorded)}"
                    + said,
                    self._recorded_ns,
                )
            )
        return problems

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        """Keep what the recorder last said, so a lost recorder's report says why.

        The word of a recorder that went stays until one records every campaign topic
        again: a new recorder's first OK is not the old one's reason. A recorder that says
        ERROR has finished its bag: from then nothing is recorded, until one says OK.
        """
        for status in msg.status:
            if not self._is_recorder(status.name):  # the node's fully qualified name
                continue
            if status.level != OK:
                level = _LEVEL_NAMES.get(status.level, repr(status.level))
                self._recorder_said = f"{level} {status.message}"
                if status.level == ERROR:
                    # Now, not at the next look: a frame that ends after this is in no bag.
                    self._recorder_ended = True
                    self._unrecorded = self._campaign_topics()
            else:
                self._recorder_ended = False
                if not self._unrecorded:
                    self._recorder_said = ""

    def _watch_recorder(self, now: int, wall: float) -> None:
        """Look (a few times a second) whether the recorder still records every topic."""
        if not self.recorder or wall - self._recorder_checked_wall < _RECORDER_CHECK_S:
            return
        self._recorder_checked_wall = wall
        topics = self._campaign_topics()
        self._unrecorded = (
            topics if self._recorder_ended else [t for t in topics if not self._recorded(t)]
        )
        if not self._unrecorded:
            self._recorded_ns = now

    def _pause_on(self, problems: list[Problem], now: int, wall: float) -> bool:
        """Pause on ``problems`` once confirmed; True when the loop may go on."""
        if not self.campaign.is_paused:
            if self._suspect_wall is None:
                self._suspect_wall, self._suspect_ns = wall, now
            waited = wall - self._suspect_wall
            moved = now > self._suspect_ns
            if not ((moved and waited >= _CONFIRM_S) or waited >= _HELD_S):
                return False  # not confirmed yet: send nothing meanwhile
            self._paused_wall = wall
        for fault in self.campaign.pause(problems, _wall_clock()):
            line = (
                f"campaign paused at frame {self.campaign.next_frame()}: {fault.line()}; "
                + self._what_next(fault.reason)
            )
            # rclpy wants one severity per call site.
            if fault.level == "ERROR":
                self.get_logger().error(line)
            else:
                self.get_logger().warning(line)
            if fault.reason == "vented_command":
                self._call_enable(False, wall)  # the operator's vent holds until enable
            self._publish_report("paused", now, wall)
            self._publish_diagnostics()  # now, not at the next second: a pause may be short
            if self.on_fault == "stop":
                self._stop(f"on_fault is stop: {fault.line()}", now, wall)
                return False
        self._clear(problems, now, wall)
        if self.max_pause_s and wall - (self._paused_wall or wall) > self.max_pause_s:
            reasons = ", ".join(self.campaign.paused)
            self._stop(
                f"paused for more than max_pause_s {self.max_pause_s} s ({reasons})", now, wall
            )
            return False
        if (
            self.auto_enable
            and self._valves_need_enable(problems)
            and wall - self._enable_wall >= _ENABLE_EVERY_S
        ):
            self._call_enable(True, wall)
        held = self.sim_time and wall - self._clock_seen[1] > _HELD_S
        if held and {p.reason for p in problems} == {"mocap_stale"}:
            # Nothing moves while a lock-step clock holds: try the frame again.
            self.get_logger().warning(
                "the clock is held (lock-step): retrying despite stale mocap"
            )
            self.campaign.clear([], now, _wall_clock())
            return True
        return False

    def _resume(self, problems: list[Problem], now: int, wall: float) -> bool:
        """Close the pause once nothing is wrong; True when frames may go out again."""
        self._clear(problems, now, wall)
        if self.campaign.is_paused:
            return False
        paused_s = wall - (self._paused_wall or wall)
        self._paused_wall = self._suspect_wall = None
        # The next slot stays where it was if it is still ahead (a pause shorter than a
        # slot, or a held lock-step clock): never two commands at one time.
        anchor = max(now, self.slots.next_due_ns or now)
        self.slots = PeriodicSchedule(self.period_ns)
        self.slots.start(anchor)
        redo = self.campaign.redo
        self.get_logger().info(
            f"campaign resumed at arm time {now / _NS:.3f} s after {paused_s:.1f} s of wall "
            f"time; " + (f"redoing frames {redo}" if redo else "nothing to redo")
        )
        self._publish_report("running", now, wall)
        return True

    def _clear(self, problems: list[Problem], now: int, _wall: float) -> None:
        for fault in self.campaign.clear(problems, now, _wall_clock()):
            self.get_logger().info(f"cleared: {fault.line()}")

    def _valves_need_enable(self, problems: list[Problem]) -> bool:
        reasons = {p.reason for p in problems}
        valve = reasons & {
            "valves_disabled",
            "vented_watchdog",
            "vented_command",
            "device_error",
            "estop",
        }
        return bool(valve) and "valve_state_silent" not in reasons

    def _call_enable(self, on: bool, wall: float) -> None:
        self._enable_wall = wall
        if not self.enable_client.service_is_ready():
            self.get_logger().warning(
                f"cannot {'enable' if on else 'disable'} the valves: no enable service",
                throttle_duration_sec=10.0,
            )
            return
        future = self.enable_client.call_async(SetBool.Request(data=on))

        def done(result) -> None:
            response = result.result()
            if response is not None:
                self.get_logger().info(
                    f"valves {'enable' if on else 'disable'}: {response.message}"
                )

        future.add_done_callback(done)

    def _what_next(self, reason: str) -> str:
        if reason == "mocap_stale":
            return "waiting for tip poses (softarm mocap check; is the tip body tracked?)"
        if reason == "valve_state_silent":
            return "waiting for the valve bridge (is valve_bridge running?)"
        if reason == "recorder_lost":
            return (
                f"waiting for a recorder named {self.recorder!r} (its bag ends here; a new "
                "one records the rest into a new bag)"
            )
        if self.auto_enable:
            return "enabling the valves once they can be (auto_enable)"
        return "waiting for the operator: softarm valves enable"

    def _stop(self, why: str, now: int, wall: float) -> None:
        self.campaign.stop(why)
        self.get_logger().error(
            f"campaign stopped: {why}; resume with {self.campaign.resume_hint()}"
        )
        self._end("stopped", now, wall)
        self.exit_code = EXIT_ERROR

    def _finish(self, now: int, wall: float) -> None:
        self.get_logger().info(
            f"campaign done: {len(self.campaign.attempts)} frames published, "
            f"{len(self.campaign.done)} done"
        )
        self._end("complete", now, wall)

    def _end(self, outcome: str, now: int, wall: float) -> None:
        self.finished = True
        self._outcome = outcome
        report = self._publish_report(outcome, now, wall)
        # The final status now, as task_node's and ik_controller's stops do: under run_node
        # the loop ends with the campaign, before the 1-s status timer would say it. The
        # wait for the report's acks that follows keeps the process up while it goes out.
        self._publish_diagnostics()
        wait_delivered([self.report_pub])
        self.get_logger().info(
            f"campaign report: {outcome}; {report['frames']['done']}/{report['frames']['total']} "
            f"frames done, {report['attempts']} attempts, {report['redone_frames']} frames "
            f"redone, failed attempts by reason {report['failed_by_reason']}, "
            f"{report['arm_time_lost_s']} s of arm time lost, {len(report['faults'])} faults"
        )
        for fault in self.campaign.faults:
            self.get_logger().info(f"campaign report: fault {fault.line()}")

    def close(self) -> None:
        """Interrupted (Ctrl-C, SIGTERM): report what is left, how to resume, and exit 130.

        The exit code matters: a supervisor or script that sees 0 takes the bag for a
        whole campaign.
        """
        if self.finished:
            return
        self.exit_code = EXIT_INTERRUPTED
        if self.slots is None:
            self.get_logger().warning("campaign interrupted before its first frame")
            return
        now = self.get_clock().now().nanoseconds
        self.get_logger().warning(
            f"campaign interrupted: resume with {self.campaign.resume_hint()}"
        )
        self._end("interrupted", now, time.monotonic())

    # ----- output
    def _publish_report(self, outcome: str, now: int, wall: float) -> dict:
        report = self.campaign.report(outcome, now_ns=now, wall_s=wall - self._wall_start)
        self.report_pub.publish(String(data=json.dumps(report, sort_keys=True)))
        return report

    def _publish_diagnostics(self) -> None:
        campaign = self.campaign
        values = {
            "done": len(campaign.done),
            "total": campaign.total,
            "attempts": len(campaign.attempts),
            "redo": campaign.redo,
            "paused": ", ".join(campaign.paused) or "no",
        }
        values.update({f"{topic} malformed": n for topic, n in self.malformed.items()})
        done = f"{len(campaign.done)}/{campaign.total} done"
        if campaign.stopped is not None:
            level, message = ERROR, f"stopped: {campaign.stopped}"
        elif self._outcome == "complete":
            level, message = OK, f"complete: {done}"
        elif self._outcome == "interrupted":
            level, message = WARN, f"interrupted: {done}; resume with {campaign.resume_hint()}"
        elif campaign.is_paused:
            errors = any(f.level == "ERROR" for f in campaign.paused.values())
            level = ERROR if errors else WARN
            message = "paused: " + "; ".join(f.line() for f in campaign.paused.values())
        elif self.slots is None:
            level, message = OK, "waiting before frame 0 for: " + ", ".join(self._waiting)
        else:
            level, message = OK, f"running: {done}"
        self.diagnostics.publish(level, message, values)

    def _progress(self, frame: int, *, force: bool = False) -> None:
        campaign = self.campaign
        done, total = len(campaign.done), campaign.total
        if not self.watch_valves and not self.watch_pose:
            done = len(campaign.attempts)
        wall = time.monotonic()
        if not force and done != total and wall - self._last_log < _PROGRESS_S:
            return
        self._last_log = wall
        now = self.get_clock().now().nanoseconds
        arm_s = (now - self._arm_start_ns) / _NS
        left = total - done
        arm_left = left * self.period_ns / _NS
        wall_s = wall - self._wall_start
        if not self.sim_time:
            estimate = f"about {arm_left:.0f} s of wall time"
        elif arm_s > 0 and wall_s > 0:
            estimate = (
                f"about {arm_left * wall_s / arm_s:.0f} s of wall time at {arm_s / wall_s:.1f}x"
            )
        else:
            estimate = "wall time not known yet"
        redone = len({a.frame for a in campaign.attempts if a.verdict is not None})
        self.get_logger().info(
            f"frame {frame}: {done}/{total} done"
            + (f" ({redone} redone)" if redone else "")
            + f", arm time {arm_s:.0f} s, left {arm_left:.0f} s of arm time, {estimate}"
        )

    # ----- the gate
    def _watched(self) -> str:
        return ", ".join(
            t
            for t, on in (("valve_state", self.watch_valves), ("tip_pose", self.watch_pose))
            if on
        )

    def _gate(self, now: int, wall: float) -> bool:
        """Whether frame 0 may go out; logs what it waits for when that changes."""
        missing = self._gate_missing(now)
        if missing:
            self._gate_ok_wall = None
        elif self._gate_ok_wall is None:
            self._gate_ok_wall = wall
        # Log when what is missing changes (not its details), and now and then.
        keys = tuple(m.split(" (")[0] for m in missing)
        if keys != self._waiting or (missing and wall - self._waiting_logged > _WAITING_S):
            self._waiting, self._waiting_logged = keys, wall
            if missing:
                self.get_logger().info("waiting before frame 0 for: " + "; ".join(missing))
        disabled = any(m.startswith("valves enabled") for m in missing)
        if self.auto_enable and disabled and wall - self._enable_wall >= _ENABLE_EVERY_S:
            self._call_enable(True, wall)
        return not missing and wall - self._gate_ok_wall >= SETTLE_S

    def _gate_missing(self, now: int) -> list[str]:
        missing = []
        have = self.count_subscribers(self.resolve_topic_name("pressure_command"))
        if have < self.min_subscribers:
            missing.append(f"{self.min_subscribers} subscribers on pressure_command (have {have})")
        if self.recorder:
            absent = [t for t in self._campaign_topics() if not self._recorded(t)]
            if absent:
                missing.append(f"recorder {self.recorder!r} recording {', '.join(absent)}")
        if self.wait_for_data:
            state, pose_ns = self.evidence.last_state, self.evidence.last_pose_ns
            if self.watch_valves and state is None:
                missing.append("a valve_state (none yet)")
            if self.watch_pose and pose_ns is None:
                missing.append("tip poses (none yet)")
            problems = assess(
                now,
                self.limits,
                state,
                pose_ns,
                0,
                watch_valves=self.watch_valves and state is not None,
                watch_pose=self.watch_pose and pose_ns is not None,
            )
            for problem in problems:
                if problem.reason == "mocap_stale":
                    missing.append(f"fresh tip poses ({problem.detail})")
                elif problem.reason == "valve_state_silent":
                    missing.append(f"a fresh valve_state ({problem.detail})")
                else:
                    missing.append(f"valves enabled ({problem.detail}): softarm valves enable")
        return missing

    def _campaign_topics(self) -> list[str]:
        """The topics the recorder must record: the commands and what the frames are judged on."""
        topics = ["pressure_command"]
        topics += ["valve_state"] if self.watch_valves else []
        topics += ["tip_pose"] if self.watch_pose else []
        return topics

    def _recorded(self, topic: str) -> bool:
        name = self.resolve_topic_name(topic)
        for info in self.get_subscriptions_info_by_topic(name):
            if self._is_recorder(info.node_namespace.rstrip("/") + "/" + info.node_name):
                return True
        return False

    def _is_recorder(self, full_name: str) -> bool:
        """Whether the node ``full_name`` is the recorder (``recorder``: a name or a full one)."""
        return self.recorder in (full_name, full_name.rsplit("/", 1)[-1])


def _wall_clock() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime())


def main(args: list[str] | None = None) -> int:
    """Run the campaign; exit 0 once every frame happened, 2 when it cannot go on."""
    return run_node(Collector, args, executor="events")
