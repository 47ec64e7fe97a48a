"""The collector node in free-running (system) time: the schedule's frames, paced, resumable."""

from __future__ import annotations

import json
import re

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from harness import Probe
from softarm_common.ros import COMMAND_QOS, from_stamp
from softarm_ik.data.campaign import CollectionConfig, Schedule

_REPORT_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


def said(array: DiagnosticArray, prefix: str) -> list[DiagnosticStatus]:
    """The collector's statuses in ``array`` whose message starts with ``prefix``."""
    return [
        s for s in array.status if s.name == "/softarm/collector" and s.message.startswith(prefix)
    ]


def run_collector(launch, probe: Probe, topic: str, **params) -> list:
    from softarm_msgs.msg import PressureCommand

    received = probe.subscribe(PressureCommand, f"/softarm/{topic}", COMMAND_QOS)
    collector = launch.node(
        "softarm_ik",
        "collector",
        namespace="/softarm",
        remap={"pressure_command": topic},
        # Nothing to watch here: no valves, no mocap, no recorder.
        params={
            "period_s": 0.1,
            "seed": 3,
            "mode": "independent",
            "recorder": "",
            "watch_valves": False,
            "watch_pose": False,
            **params,
        },
    )
    assert collector.wait(30) == 0
    assert "campaign done" in collector.log()
    return received.messages


def test_free_running_frames_follow_the_schedule_one_period_apart(launch, probe) -> None:
    messages = run_collector(launch, probe, "cmd_a", n_frames=12)
    expected = Schedule(CollectionConfig(mode="independent", period_s=0.1), 3).frames(0, 12)
    assert np.array_equal([m.pressure_kpa for m in messages], expected)
    stamps = np.array([from_stamp(m.header.stamp) for m in messages]) / 1e9
    gaps = np.diff(stamps)
    assert np.all(gaps > 0.05) and abs(np.median(gaps) - 0.1) < 0.02
    assert messages[0].header.frame_id == "softarm_base"


def test_resuming_publishes_the_remaining_frames_unchanged(launch, probe) -> None:
    messages = run_collector(launch, probe, "cmd_b", n_frames=12, start_frame=7)
    expected = Schedule(CollectionConfig(mode="independent", period_s=0.1), 3).frames(7, 12)
    assert np.array_equal([m.pressure_kpa for m in messages], expected)


def test_bad_parameters_stop_the_collector_with_a_clear_error(launch) -> None:
    collector = launch.node("softarm_ik", "collector", params={"mode": "spiral"})
    assert collector.wait(20) == 2
    assert "spiral" in collector.log()


def test_a_malformed_valve_state_is_dropped_with_an_error(launch, probe) -> None:
    # valve_state is read from its bytes: bytes too short for the type are no evidence
    # of the valves' state, said at ERROR; the collector keeps running.
    from softarm_common.cdr import ValveStateWriter
    from softarm_common.ros import STATE_QOS
    from softarm_msgs.msg import ValveState

    collector = launch.node(
        "softarm_ik",
        "collector",
        namespace="/softarm",
        remap={"pressure_command": "cmd_c", "valve_state": "state_c"},
        params={"period_s": 0.5, "n_frames": 1000, "recorder": "", "watch_pose": False},
    )
    states = probe.publisher(ValveState, "/softarm/state_c", STATE_QOS)
    probe.wait_for_subscribers(states)
    whole = ValveStateWriter("softarm_base").of(
        0, [0.0] * 6, [0.0] * 6, enabled=True, status=0, detail="ok"
    )
    states.publish(whole[:-6])  # the detail cut
    log = collector.wait_for_log("valve_state dropped")
    assert "valve_state dropped (1 malformed so far): a valve_state too short" in log
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
    diagnostics.wait(
        lambda a: any(
            kv.key == "valve_state malformed" and kv.value == "1"
            for status in a.status
            for kv in status.values
        ),
        20.0,
    )
    assert collector.alive()


def test_a_stop_says_why_in_the_report_and_on_diagnostics_before_exiting(launch, probe) -> None:
    # No valve_state ever comes (the bridge is silent) and on_fault is stop: the first
    # fault ends the campaign, under run_node, exit 2.
    from softarm_msgs.msg import PressureCommand

    received = probe.subscribe(PressureCommand, "/softarm/cmd_d", COMMAND_QOS)
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics", 100)
    reports = probe.subscribe(String, "/softarm/report_d", _REPORT_QOS)
    collector = launch.node(
        "softarm_ik",
        "collector",
        namespace="/softarm",
        remap={
            "pressure_command": "cmd_d",
            "valve_state": "state_d",
            "campaign_report": "report_d",
        },
        params={
            "period_s": 0.1,
            "n_frames": 1000,
            "recorder": "",
            "watch_pose": False,
            "wait_for_data": False,
            "state_timeout_s": 0.3,
            "on_fault": "stop",
        },
    )
    assert collector.wait(30) == 2
    assert received.messages  # frames went out before the fault
    log = collector.log()
    line = re.search(
        r"campaign stopped: (.+); resume with (start_frame:=\d+ redo_frames:=.*)", log
    )
    assert line, log
    reason, resume = line[1], line[2].strip()
    assert reason.startswith("on_fault is stop: valve_state_silent (no valve_state"), reason
    # Its final status reached /diagnostics, though the loop ended with the stop.
    diagnostics.wait(lambda a: bool(said(a, "stopped: ")), 5)
    final = [s for a in diagnostics.messages for s in said(a, "stopped: ")]
    assert [s.level for s in final] == [DiagnosticStatus.ERROR]
    assert final[0].message == f"stopped: {reason}"
    # The report says why, beside its outcome and how to resume.
    report = json.loads(
        reports.wait(lambda m: json.loads(m.data)["outcome"] != "running", 10).data
    )
    assert report["outcome"] == "stopped"
    assert report["stopped_reason"] == reason
    assert report["resume"] == resume
