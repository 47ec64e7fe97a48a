"""mocap_node: NOKOV XINGYING tracker poses over VRPN, published as the tip pose in the arm base.

A thin node: parameters, publishers, diagnostics (judged by ``softarm_mocap.health``).
The VRPN client runs the socket on its own thread and hands every report to
``BodyTracker``, which drops lost tracking and computes the tip in
``softarm_base``; poses are published
straight from that thread, so latency does not wait on the executor. Stale
bodies and a silent connection are checked on a steady-clock timer, so they are
noticed even while a simulated clock is held.
"""

from __future__ import annotations

import math
import threading
import time

from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from softarm_common.cdr import PoseWriter
from softarm_common.health import Holds
from softarm_common.ros import (
    POSE_QOS,
    STATE_QOS,
    Diagnostics,
    declare,
    run_node,
)
from softarm_mocap.base_params import declare_base
from softarm_mocap.bodies import (
    DEFAULT_MAX_REACH_M,
    DEFAULT_TIP_BODY,
    LISTED_NAMES,
    BodyTracker,
    name_list,
    topic_token,
)
from softarm_mocap.frames import WorldFrame
from softarm_mocap.health import RATE_WARN_FRACTION, ClientStatus, mocap_health
from softarm_mocap.stamping import ServerClockOffset
from softarm_mocap.vrpn import DEFAULT_PORT, ConnectionState, TrackerReport, VrpnClient

BASE_FRAME = "softarm_base"
WORLD_FRAME = "world"
_WATCH_PERIOD_S = 0.05
_DIAGNOSTICS_PERIOD_S = 1.0


class MocapNode(Node):
    """Publishes ``tip_pose`` (and optionally ``bodies/<name>``) from a VRPN server."""

    def __init__(self) -> None:
        super().__init__("mocap_node")
        host = declare(self, "host", "127.0.0.1", "VRPN server (the XINGYING PC) address")
        port = declare(self, "port", DEFAULT_PORT, "VRPN server TCP port", lo=1, hi=65535)
        tip_body = declare(
            self,
            "tip_body",
            DEFAULT_TIP_BODY,
            "tracker (XINGYING rigid body) name of the tip, 'Name' or 'Name@host'",
        )
        base_body, base = declare_base(self)
        scale = declare(
            self,
            "position_scale",
            1.0,
            "factor from the server's position units to metres (1.0: metres, 0.001: mm)",
            lo=1e-6,
            hi=1e3,
        )
        up_axis = declare(
            self,
            "up_axis",
            "z_up",
            "the server's up axis: z_up or y_up (a bare y would reach ROS as the boolean true)",
            choices=["z_up", "y_up", "z", "y"],
        )[0]
        stale_s = declare(
            self,
            "stale_timeout_s",
            0.5,
            "a body with no valid pose for this long is reported stale (s)",
            lo=0.01,
            hi=60.0,
        )
        max_reach_m = declare(
            self,
            "max_reach_m",
            DEFAULT_MAX_REACH_M,
            "a tip pose farther than this from the base is dropped, never published, and "
            "counted on /diagnostics (tip_dropped.out_of_reach) (m)",
            lo=0.01,
            hi=100.0,
        )
        self._expected_hz = declare(
            self,
            "expected_rate_hz",
            360.0,
            "rate each body should report at (Hz; XINGYING's capture rate); 0: do not check",
            lo=0.0,
            hi=10000.0,
        )
        reliable = declare(
            self, "reliable", False, "publish poses reliable instead of sensor-data QoS"
        )
        stamp_source = declare(
            self,
            "stamp_source",
            "server",
            "pose stamps: 'server' (server time mapped onto the node clock by the least "
            "observed delay: a stall keeps the spacing) or 'arrival' (node clock at receipt)",
            choices=["arrival", "server"],
        )
        self._world_poses = declare(
            self,
            "publish_world_poses",
            False,
            "also publish every body's world pose on bodies/<name> (frame world)",
        )
        self._tracker = BodyTracker(
            WorldFrame(scale, up_axis),
            tip_body,
            base_body,
            base,
            stale_s,
            max_reach_m=max_reach_m,
        )
        self._server_stamps = ServerClockOffset() if stamp_source == "server" else None
        self._qos = STATE_QOS if reliable else POSE_QOS
        self._tip_pub = self.create_publisher(PoseStamped, "tip_pose", self._qos)
        self._tip_msg = PoseWriter(BASE_FRAME)
        self._world_msg = PoseWriter(WORLD_FRAME)
        self._body_pubs: dict[str, object] = {}
        self._lock = threading.Lock()
        self._published = 0
        self._no_clock = 0
        self._last_report_s = 0.0
        self._silence_warned = False
        self._scale_warned = False
        self._slow = ""  # the bodies below their expected rate, as last said
        self._restarts_said = 0
        self._reach_warned = 0
        self._started_s = time.monotonic()
        self._holds = Holds(stale_s)
        self._judge_from_s = 0.0  # after a hold, bodies and silence are judged from then
        self._diagnostics = Diagnostics(self, hardware_id=f"vrpn://{host}:{port}")
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(_WATCH_PERIOD_S, self._watch, clock=steady)
        self.create_timer(_DIAGNOSTICS_PERIOD_S, self._publish_diagnostics, clock=steady)
        self._client = VrpnClient(
            host,
            port,
            on_report=self._on_report,
            on_state=self._on_state,
            clock=lambda: self.get_clock().now().nanoseconds,
        )
        self.get_logger().info(
            f"VRPN {host}:{port}: tip {self._tracker.tip_body!r}, "
            + (
                f"base {self._tracker.base_body!r}"
                if self._tracker.base_body
                else f"fixed base transform {base.position.tolist()} {base.orientation.tolist()}"
            )
            + f", scale {scale}, {up_axis}-up, stamps from {stamp_source}"
        )

    def start(self) -> None:
        """Connect to the server (``run_node``, parameters passed)."""
        self._client.start()

    def close(self) -> None:
        """Disconnect from the server."""
        self._client.stop()

    # ------------------------------------------------------------ client thread

    def _on_state(self, state: ConnectionState, detail: str) -> None:
        log = self.get_logger()
        if state is ConnectionState.CONNECTED:
            with self._lock:
                self._last_report_s = time.monotonic()
                self._silence_warned = False
                if self._server_stamps is not None:
                    self._server_stamps.reset()
            log.info(detail)
        elif state is ConnectionState.DISCONNECTED:
            log.warning(detail, throttle_duration_sec=10.0)

    def _on_report(self, report: TrackerReport, arrival_ns: int) -> None:
        now_s = time.monotonic()
        with self._lock:
            self._last_report_s = now_s
            self._silence_warned = False
            update = self._tracker.update(
                report.sender, report.sensor, report.position, report.orientation_xyzw, now_s
            )
            if update is None or update.world is None:
                return
            no_clock = 0
            restarted = ""
            if arrival_ns == 0:
                self._no_clock += 1  # simulated time before the first /clock
                no_clock = self._no_clock
            else:
                stamp_ns = arrival_ns
                stamps = self._server_stamps
                if stamps is not None:
                    server_ns = round(report.server_time_s * 1e9)
                    stamp_ns = stamps.stamp(server_ns, arrival_ns)
                    if stamps.restarts != self._restarts_said:
                        self._restarts_said = stamps.restarts
                        restarted = stamps.last_restart
                if update.tip is not None:
                    self._published += 1
        if restarted:
            self.get_logger().warning(
                f"pose stamps jump: the server clock's offset started over "
                f"({self._restarts_said} so far): {restarted}",
                throttle_duration_sec=5.0,
            )
        if no_clock:
            self.get_logger().warning(
                f"poses dropped: use_sim_time is set and no /clock has arrived yet "
                f"({no_clock} so far); is the simulation's clock running?",
                throttle_duration_sec=2.0,
            )
            return
        if update.recovered:
            self.get_logger().info(f"body {update.body!r} tracked again")
        if update.tip is not None:
            self._tip_pub.publish(self._tip_msg.of(*update.tip, stamp_ns))
        if self._world_poses:
            self._body_publisher(update.body).publish(self._world_msg.of(*update.world, stamp_ns))

    def _body_publisher(self, body: str) -> object:
        publisher = self._body_pubs.get(body)
        if publisher is None:
            topic = "bodies/" + topic_token(body)
            publisher = self._body_pubs[body] = self.create_publisher(
                PoseStamped, topic, self._qos
            )
        return publisher

    # ------------------------------------------------------------ timers

    def _watch(self) -> None:
        """Report stale bodies, a silent connection and implausible units (steady clock)."""
        now_s = time.monotonic()
        log = self.get_logger()
        held_s = self._holds.check(now_s)
        if held_s is not None:
            # The reports of the hold still wait in the socket for the client's thread:
            # judged now, every body would look stale and the server silent.
            self._judge_from_s = now_s + self._tracker.stale_timeout_s
            log.warning(
                f"mocap_node was held for {held_s:.2f} s ({self._holds.count} so far): the "
                "computer is too loaded for it, and the poses of that time reach tip_pose "
                f"late; bodies are judged again in {self._tracker.stale_timeout_s} s, once "
                "the reports that waited are read"
            )
        if now_s < self._judge_from_s:
            return
        with self._lock:
            stale = self._tracker.newly_stale(now_s, self._started_s)
            silent_s = now_s - self._last_report_s
            silent = (
                self._client.state is ConnectionState.CONNECTED
                and not self._silence_warned
                and silent_s > self._tracker.stale_timeout_s
            )
            if silent:
                self._silence_warned = True
            far = self._tracker.implausible_position
            out_of_reach = self._tracker.tip_out_of_reach
            farthest = self._tracker.farthest_tip
        seen = name_list(list(self._client.senders_seen))
        for state in stale[:LISTED_NAMES]:
            reason = f" (last report dropped: {state.last_reason})" if state.last_reason else ""
            log.warning(
                f"body {state.name!r} stale: no valid pose for more than "
                f"{self._tracker.stale_timeout_s} s{reason}; trackers seen: {seen}"
            )
        if len(stale) > LISTED_NAMES:
            rest = [state.name for state in stale[LISTED_NAMES:]]
            log.warning(f"{len(rest)} more bodies stale: {name_list(rest)}")
        if out_of_reach > self._reach_warned and farthest is not None:
            if not self._reach_warned:
                log.warning(
                    f"tip pose {math.dist(farthest, (0, 0, 0)):.3g} m from the base, beyond "
                    f"max_reach_m {self._tracker.max_reach_m} m: dropped, not published "
                    "(position_scale, the base body or the tip body wrong?); counted on "
                    "/diagnostics as tip_dropped.out_of_reach",
                )
            self._reach_warned = out_of_reach
        if silent:
            log.warning(
                f"connected to VRPN server {self._client.host}:{self._client.port} but no "
                f"tracker reports for {silent_s:.1f} s: in XINGYING, is VRPN enabled under "
                f"Data Casting and are rigid bodies {list(self._tracker.required)} tracked?"
            )
        if far is not None and not self._scale_warned:
            self._scale_warned = True
            log.warning(
                f"a body is {math.dist(far, (0, 0, 0)):.0f} m from the world origin: is "
                f"position_scale right (0.001 if XINGYING sends mm)?"
            )

    def _publish_diagnostics(self) -> None:
        now_s = time.monotonic()
        client = ClientStatus.of(self._client)
        with self._lock:
            health = mocap_health(
                client,
                self._tracker,
                now_s,
                expected_hz=self._expected_hz,
                published=self._published,
                no_clock=self._no_clock,
                stamp_restarts=self._restarts_said,
                holds=self._holds,
            )
        self._diagnostics.publish(health.level, health.message, health.values)
        slow = str(health.values["slow"])
        if slow != self._slow:
            if slow:
                self.get_logger().warning(
                    f"tracking below {RATE_WARN_FRACTION * 100:.0f} % of expected_rate_hz: {slow}"
                )
            else:
                self.get_logger().info("every body back at its expected rate")
            self._slow = slow


def main(args: list[str] | None = None) -> int:
    """Run mocap_node until SIGINT or SIGTERM."""
    return run_node(MocapNode, args)
