"""mocap_node as a real process against a VrpnServer in the test process, over loopback."""

from __future__ import annotations

import itertools
import math
import re
import signal
import threading
import time
from collections.abc import Callable

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock

from harness import Probe, diag_values, mocap_node_on
from softarm_common.ros import POSE_QOS, STATE_QOS, from_stamp, to_stamp
from softarm_mocap.frames import Y_UP_TO_Z_UP, Pose
from softarm_mocap.vrpn import VrpnServer

SENTINEL = (999999.9999,) * 3, (999999.9999,) * 4
Q_Z90 = (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5))


class Feeder:
    """Publishes the current poses of named bodies at ``rate_hz`` from a thread.

    ``burst`` reports go out back to back every ``burst / rate_hz`` seconds, as a server
    that batches its writes sends them.
    """

    def __init__(
        self,
        server: VrpnServer,
        rate_hz: float,
        server_clock: Callable[[], float] | None = None,
        burst: int = 1,
    ) -> None:
        self.server = server
        self.poses: dict[str, tuple] = {}
        self._period = burst / rate_hz
        self._burst = burst
        self._clock = server_clock
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_time = time.monotonic()
        while not self._stop.is_set():
            for _ in range(self._burst):
                for name, (position, quat) in list(self.poses.items()):
                    stamp = self._clock() if self._clock else None
                    self.server.publish(name, position, quat, time_s=stamp)
            next_time += self._period
            self._stop.wait(max(0.0, next_time - time.monotonic()))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


def mocap_diag(array: DiagnosticArray) -> bool:
    return any(s.name.endswith("mocap_node") for s in array.status)


def position(msg: PoseStamped) -> np.ndarray:
    p = msg.pose.position
    return np.array([p.x, p.y, p.z])


def orientation(msg: PoseStamped) -> np.ndarray:
    q = msg.pose.orientation
    return np.array([q.x, q.y, q.z, q.w])


def near(msg: PoseStamped, xyz, quat=(0, 0, 0, 1), tol: float = 1e-6) -> bool:
    return bool(
        np.allclose(position(msg), xyz, atol=tol)
        and abs(abs(np.dot(orientation(msg), quat)) - 1) < tol
    )


def test_tip_in_base_dropout_stale_and_server_restart(launch, probe: Probe) -> None:
    server = VrpnServer(port=0).start()
    port = server.port
    node = launch.node(
        "softarm_mocap",
        "mocap_node",
        params={
            "port": port,
            "tip_body": "Tip@xingying",
            "base_body": "Base",
            "position_scale": 0.001,
            "stale_timeout_s": 0.3,
            "expected_rate_hz": 100.0,
            "publish_world_poses": True,
        },
        namespace="/softarm",
    )
    tips = probe.subscribe(PoseStamped, "/softarm/tip_pose", POSE_QOS)
    bodies = probe.subscribe(PoseStamped, "/softarm/bodies/Tip", POSE_QOS)
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
    assert server.wait_for_clients(1, timeout=20), node.log()
    feeder = Feeder(server, rate_hz=100)
    try:
        # Base at (1, 2, 0) m turned 90 degrees about z; the tip 0.3 m along world +y
        # from it, turned the same: in softarm_base, the tip is at +0.3 m on x.
        feeder.poses["Base"] = ((1000.0, 2000.0, 0.0), Q_Z90)
        feeder.poses["Tip"] = ((1000.0, 2300.0, 0.0), Q_Z90)
        tip = tips.wait(lambda m: near(m, [0.3, 0, 0]), timeout=20)
        assert tip.header.frame_id == "softarm_base"
        assert abs(from_stamp(tip.header.stamp) * 1e-9 - time.time()) < 2.0
        world = bodies.wait(lambda m: near(m, [1.0, 2.3, 0], Q_Z90), timeout=10)
        assert world.header.frame_id == "world"
        good = diagnostics.wait(
            lambda a: mocap_diag(a) and float(diag_values(a).get("Tip.rate_hz") or 0) > 50,
            timeout=10,
        )
        values = diag_values(good)
        assert values["connection"] == "connected"
        assert "Base:" in values["senders_seen"] and "Tip:" in values["senders_seen"]
        assert values["Tip.expected_hz"] == "100.0"
        assert good.status[0].level == b"\x00", good.status[0].message

        # Lost tracking of the tip: sentinels are dropped, never published, and the
        # tip goes stale (log and diagnostics).
        feeder.poses["Tip"] = SENTINEL
        # (A loaded machine may have logged the bodies stale once before the first
        # reports; this stale line is the one that names the sentinel.)
        node.wait_for_log("last report dropped: sentinel", timeout=10)
        assert "body 'Tip' stale" in node.log()
        published = len(tips.messages)
        stale = diagnostics.wait(
            lambda a: (
                mocap_diag(a)
                and diag_values(a).get("Tip.stale") == "True"
                and int(diag_values(a).get("Tip.dropped.sentinel", 0)) > 20
            ),
            timeout=10,
        )
        assert stale.status[0].level == b"\x01"
        assert "Tip stale" in stale.status[0].message
        assert len(tips.messages) == published
        assert all(near(m, [0.3, 0, 0]) for m in tips.messages)

        # The server goes away and comes back on the same port: poses resume.
        feeder.stop()
        server.stop()
        node.wait_for_log("no VRPN connection", timeout=10)
        server = VrpnServer(port=port).start()
        assert server.wait_for_clients(1, timeout=20), node.log()
        node.wait_for_log("but no tracker reports", timeout=10)
        feeder = Feeder(server, rate_hz=100)
        feeder.poses["Base"] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        feeder.poses["Tip"] = ((10.0, 20.0, 300.0), (0.0, 0.0, 0.0, 1.0))
        tips.wait(lambda m: near(m, [0.01, 0.02, 0.3]), timeout=20)
        node.wait_for_log("body 'Tip' tracked again", timeout=5)
        # Every stale the log said is counted once: the sentinel's, and on a loaded
        # machine one more if the node itself was held past stale_timeout_s at the start.
        diagnostics.wait(
            lambda a: (
                mocap_diag(a)
                and diag_values(a).get("reconnects") == "1"
                and diag_values(a).get("Tip.stale_events")
                == str(node.log().count("body 'Tip' stale"))
            ),
            timeout=10,
        )
    finally:
        feeder.stop()
        server.stop()
    assert node.stop(signal.SIGINT) == 0


def test_a_hold_of_the_node_itself_is_said_and_no_body_goes_stale(launch, probe: Probe) -> None:
    # SIGSTOP holds the node as a loaded computer can, while the server goes on sending:
    # the reports of the hold wait in its socket. Judged on waking, before they are
    # read, the tip would look stale and the server silent.
    with VrpnServer(port=0) as server:
        node = mocap_node_on(launch, server, stale_timeout_s=0.3, expected_rate_hz=0.0)
        tips = probe.subscribe(PoseStamped, "/softarm/tip_pose", POSE_QOS)
        diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
        feeder = Feeder(server, rate_hz=100)
        feeder.poses["arm_tip"] = ((0.0, 0.0, 0.25), (0.0, 0.0, 0.0, 1.0))
        try:
            tips.wait(timeout=20)
            node.send(signal.SIGSTOP)
            time.sleep(1.0)  # the hold itself
            node.send(signal.SIGCONT)
            node.wait_for_log("mocap_node was held for", timeout=10)
            tips.clear()
            tips.wait(timeout=5)  # poses go on
            held = diagnostics.wait(
                lambda a: mocap_diag(a) and int(diag_values(a).get("held_events", 0)) >= 1,
                timeout=10,
            )
        finally:
            feeder.stop()
        after = node.log().split("mocap_node was held for", 1)[1]
        assert re.match(r" \d+\.\d\d s \(\d+ so far\): the computer is too loaded", after)
        assert "stale" not in after and "no tracker reports" not in after, after
        assert float(diag_values(held)["longest_hold_s"]) >= 0.9
        assert held.status[0].level == b"\x00", held.status[0].message
        assert node.stop(signal.SIGINT) == 0


def test_a_body_below_its_expected_rate_is_said_at_warn_and_when_back(launch) -> None:
    with VrpnServer(port=0) as server:
        node = mocap_node_on(launch, server, expected_rate_hz=100.0)
        slow = Feeder(server, rate_hz=30)
        slow.poses["arm_tip"] = ((0.0, 0.0, 0.25), (0.0, 0.0, 0.0, 1.0))
        try:
            log = node.wait_for_log("of expected_rate_hz", timeout=10)
        finally:
            slow.stop()
        line = next(line for line in log.splitlines() if "of expected_rate_hz" in line)
        assert "[WARN]" in line and "tracking below 80 %" in line and "arm_tip at" in line
        assert "Hz of 100" in line
        fast = Feeder(server, rate_hz=100)
        fast.poses["arm_tip"] = ((0.0, 0.0, 0.25), (0.0, 0.0, 0.0, 1.0))
        try:
            node.wait_for_log("every body back at its expected rate", timeout=10)
        finally:
            fast.stop()
        assert node.stop(signal.SIGINT) == 0


def test_a_server_clock_that_steps_back_is_said(launch) -> None:
    # Server stamps jump where the offset estimate starts over: said at WARN, counted.
    shift = [0.0]
    with VrpnServer(port=0) as server:
        node = mocap_node_on(launch, server)
        feeder = Feeder(server, rate_hz=100, server_clock=lambda: time.time() + shift[0])
        feeder.poses["arm_tip"] = ((0.0, 0.0, 0.25), (0.0, 0.0, 0.0, 1.0))
        try:
            node.wait_for_log("connected to VRPN", timeout=10)
            time.sleep(0.5)  # a few reports on the first clock
            shift[0] = -5.0
            log = node.wait_for_log("pose stamps jump", timeout=10)
        finally:
            feeder.stop()
        line = next(line for line in log.splitlines() if "pose stamps jump" in line)
        assert "[WARN]" in line and "(1 so far)" in line and "clock went back" in line
        assert node.stop(signal.SIGINT) == 0


def test_y_up_server_fixed_base_and_server_stamps(launch, probe: Probe) -> None:
    with VrpnServer(port=0) as server:
        # The base hangs 1 m above the world origin, its z pointing down (180 about x).
        node = launch.node(
            "softarm_mocap",
            "mocap_node",
            params={
                "port": server.port,
                "tip_body": "Tip",
                "base_body": "",
                "base_transform": [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0],
                "up_axis": "y_up",
                "stamp_source": "server",
                "reliable": True,
            },
            namespace="/softarm",
        )
        tips = probe.subscribe(PoseStamped, "/softarm/tip_pose", STATE_QOS)
        assert server.wait_for_clients(1, timeout=20), node.log()
        # The tip at (0.1, 0.05, 0.7) in the Z-up world, hanging like the base, sent as
        # XINGYING does in Y-up: in softarm_base it is at (0.1, -0.05, 0.3).
        tip_z_up = Pose.of([0.1, 0.05, 0.7], [1.0, 0.0, 0.0, 0.0])
        tip_y_up = Y_UP_TO_Z_UP.inverse().compose(tip_z_up)
        np.testing.assert_allclose(tip_y_up.position, [0.1, 0.7, -0.05], atol=1e-12)
        # The server's clock is 100 s behind ours and ticks 5 ms per report, whenever the
        # report leaves (a loaded machine delays the sends, never their stamps); its
        # reports go out four at a time, so arrival times bunch.
        start, sends = time.time() - 100.0, itertools.count()
        feeder = Feeder(
            server, rate_hz=200, server_clock=lambda: start + 0.005 * next(sends), burst=4
        )
        try:
            feeder.poses["Tip"] = (tuple(tip_y_up.position), tuple(tip_y_up.orientation))
            got = tips.wait_for(lambda m: near(m, [0.1, -0.05, 0.3]), timeout=20, count=60)
        finally:
            feeder.stop()
        stamps = [from_stamp(m.header.stamp) for m in got]
        # Never back in time; equal only while the first bunched arrivals set the offset.
        assert all(b >= a for a, b in itertools.pairwise(stamps))
        # Mapped onto our clock (not 100 s back), never later than arrival.
        assert abs(stamps[-1] * 1e-9 - time.time()) < 1.0
        # The last stamps are 5 ms apart like the server's, not bunched like the arrivals.
        gaps_ms = np.diff(stamps[-20:]) * 1e-6
        assert np.median(gaps_ms) == pytest.approx(5.0, abs=0.1), gaps_ms
        assert node.stop(signal.SIGINT) == 0


def test_simulated_time_stamps_no_clock_yet_and_connected_but_silent(launch, probe: Probe) -> None:
    clock_pub = probe.publisher(Clock, "/clock")
    with VrpnServer(port=0) as server:
        node = launch.node(
            "softarm_mocap",
            "mocap_node",
            params={"port": server.port, "base_body": "", "use_sim_time": True},
            namespace="/softarm",
        )
        tips = probe.subscribe(PoseStamped, "/softarm/tip_pose", POSE_QOS)
        assert server.wait_for_clients(1, timeout=20), node.log()
        node.wait_for_log("but no tracker reports", timeout=10)
        # Before any /clock a pose has no stamp: dropped, and said at WARN.
        for _ in range(5):
            server.publish("arm_tip", (0.0, 0.0, 0.25), (0.0, 0.0, 0.0, 1.0))
        log = node.wait_for_log("no /clock has arrived yet", timeout=10)
        line = next(line for line in log.splitlines() if "no /clock has arrived yet" in line)
        assert "[WARN]" in line and "poses dropped" in line
        probe.wait_for_subscribers(clock_pub, timeout=20)
        sim_ns = 1_000_000_000 * 4321
        deadline = time.monotonic() + 20
        while not tips.messages and time.monotonic() < deadline:
            clock_pub.publish(Clock(clock=to_stamp(sim_ns)))
            server.publish("arm_tip", (0.0, 0.0, 0.25), (0.0, 0.0, 0.0, 1.0))
            time.sleep(0.02)
        tip = tips.wait(timeout=1)
        assert from_stamp(tip.header.stamp) == sim_ns
        assert near(tip, [0, 0, 0.25])
        assert node.stop(signal.SIGINT) == 0


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"base_body": "", "base_transform": [0.0, 0.0, 1.0, 0.0, 0.0, 0.0]}, "7 numbers"),
        ({"base_body": "", "base_transform": [0.0] * 7}, "zero_quaternion"),
        ({"tip_body": "Tip", "base_body": "Tip@host"}, "both 'Tip'"),
        ({"up_axis": "x_up"}, "up_axis"),
    ],
)
def test_bad_parameters_exit_with_one_clear_line(launch, params: dict, message: str) -> None:
    node = launch.node("softarm_mocap", "mocap_node", params=params, namespace="/softarm")
    assert node.wait(timeout=20) == 2
    log = node.log()
    assert message in log and "Traceback" not in log, log
