"""A campaign through the real-arm path that survives faults: no frame without the valves.

The simulated arm behind a Modbus board and a VRPN server (``fake_hardware`` devices,
a free-running clock at 10x), driven by ``valve_bridge`` and watched by ``mocap_node``
exactly as on the real arm, recorded by ``recorder``. Mid-campaign a fault is
injected: the bridge stopped (SIGSTOP) past its watchdog, the valve board's power cut
and restored, a 10-s (arm time) mocap dropout. Each time the collector pauses, says
why, enables the valves again itself (``auto_enable``, simulation only), redoes what
did not happen, and finishes its N frames; the dataset holds exactly N valid frames,
none with the valves vented, and the log and the report name the fault.

A recorder that stops mid-campaign pauses it until another one records.
The last test is the start gate: frame 0 waits until the recorder records tip_pose.
"""

from __future__ import annotations

import json
import re
import signal
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import SetBool

from bagrecord import start_recorder
from harness import Probe, wait_until
from softarm_bag import read_messages
from softarm_common.cdr import valve_state
from softarm_common.ros import COMMAND_QOS, from_stamp
from softarm_ik.data.campaign import CollectionConfig, Schedule
from softarm_ik.data.dataset import from_bags
from softarm_ik.data.validity import FrameRules
from softarm_msgs.msg import PressureCommand

NS = "/softarm"
N = 24
SEED = 3
S = 1_000_000_000
TOPICS = ["pressure_command", "valve_state", "tip_pose", "campaign_report"]
RULES = FrameRules(max_pose_age_s=1.5)


def start_rig(launch, tmp_path, **collector):
    """fake_hardware (devices), recorder, valve_bridge, mocap_node, collector."""
    fake = launch.node(
        "softarm_sim",
        "fake_hardware",
        namespace=NS,
        params={
            "interface": "devices",
            "real_time_factor": 10.0,
            "clock_step_s": 0.05,
            "pose_rate_hz": 20.0,
            "seed": 1,
        },
    )
    log = fake.wait_for_log("VRPN on", timeout=30)
    modbus, vrpn = (
        int(p) for p in re.search(r"127\.0\.0\.1:(\d+), VRPN on 127\.0\.0\.1:(\d+)", log).groups()
    )
    recorder = start_recorder(
        launch, tmp_path, "campaign", TOPICS, namespace=NS, timeout=30, use_sim_time=True
    )
    bridge = launch.node(
        "softarm_driver",
        "valve_bridge",
        namespace=NS,
        params={
            "use_sim_time": True,
            "port": modbus,
            "start_enabled": False,  # as on the real arm: the collector must wait
            # A valve_state every 0.4 s of sim time at 10x, against the collector's 1-s
            # gap limit; 10 Hz put one every 1.0 s, on the limit itself, and a frame
            # passed or failed by the clock's rounding.
            "rate_hz": 25.0,
            "io_timeout_s": 0.5,
            "reconnect_backoff_max_s": 0.5,
        },
    )
    mocap = launch.node(
        "softarm_mocap",
        "mocap_node",
        namespace=NS,
        params={"use_sim_time": True, "port": vrpn, "expected_rate_hz": 0.0},
    )
    collector_node = launch.node(
        "softarm_ik",
        "collector",
        namespace=NS,
        params={
            "use_sim_time": True,
            "n_frames": N,
            "seed": SEED,
            "min_subscribers": 2,
            "auto_enable": True,  # simulation only: on the real arm a person enables
            "max_pause_s": 60.0,
            # Generous: on a loaded machine a frame right after a resume can fail a few
            # times more (settling, a late /clock); the limit itself is a unit test.
            "max_attempts": 20,
            # 1.5 s of sim time is 150 ms of wall time at 10x: a loaded machine can stall
            # the mocap node that long.
            "max_pose_age_s": RULES.max_pose_age_s,
            "pose_timeout_s": 2.0,
            **collector,
        },
    )
    return fake, recorder, bridge, mocap, collector_node


def finish(launch, tmp_path, rig, timeout: float = 90.0):
    """Wait for the collector, stop the rest; return the dataset, the bag's last report."""
    fake, recorder, bridge, mocap, collector = rig
    code = collector.wait(timeout)
    assert code == 0, collector.log()
    assert recorder.stop() == 0
    for node in (bridge, mocap, fake):
        node.stop()
    bag = tmp_path / "campaign"
    data = from_bags([bag], rules=RULES)
    reports = [m.data for m in read_messages(bag, {f"{NS}/campaign_report": "r"}, strict=True)]
    report = json.loads(reports[-1][8:].rstrip(b"\x00").decode())
    return data, report, bag


def check_dataset(data, report, bag) -> None:
    """Exactly N valid frames, each of the schedule's once, none with the valves vented."""
    assert int(data.valid.sum()) == N, data.summary()
    expected = Schedule(CollectionConfig(), SEED).frames(0, N)
    # A redone frame goes out at the next slot: the rows need not be in schedule order.
    got = data.commanded_kpa[data.valid]
    assert all(int((got == row).all(axis=1).sum()) == 1 for row in expected)
    states = [
        (s.stamp_ns, (s.enabled, s.status))
        for s in (
            valve_state(m.data)
            for m in read_messages(bag, {f"{NS}/valve_state": "s"}, strict=True)
        )
    ]
    starts = (data.time_s * S).astype(np.int64)
    ends = np.minimum(np.append(starts[1:], starts[-1] + 3 * S), starts + 3 * S)
    for start, end in zip(starts[data.valid], ends[data.valid], strict=True):
        inside = [flags for stamp, flags in states if start < stamp < end]
        assert inside and all(enabled and status == 0 for enabled, status in inside)
    assert report["outcome"] == "complete"
    assert report["frames"]["done"] == N
    assert report["redone_frames"] >= 1 and report["arm_time_lost_s"] > 0


def wait_commands(probe_queue, count: int, timeout: float = 60.0) -> None:
    probe_queue.wait_for(count=count, timeout=timeout)


def test_a_stalled_bridge_vents_and_the_campaign_redoes_its_frames(launch, probe, tmp_path):
    commands = probe.subscribe(PressureCommand, f"{NS}/pressure_command", COMMAND_QOS)
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics", 50)
    rig = start_rig(launch, tmp_path)
    bridge, collector = rig[2], rig[4]
    clock = probe.subscribe(Clock, "/clock", 10)
    wait_commands(commands, 8)
    bridge.send(signal.SIGSTOP)
    began = from_stamp(clock.wait(timeout=10).clock)
    # 12 s of arm time, past the 7-s watchdog (the stopped reader may slow the clock down).
    clock.wait(lambda m: from_stamp(m.clock) >= began + 12 * S, timeout=60)
    bridge.send(signal.SIGCONT)
    data, report, bag = finish(launch, tmp_path, rig)
    check_dataset(data, report, bag)
    log = collector.log()
    assert "campaign paused" in log and "valve_state_silent" in log
    assert "vented_watchdog" in log and "campaign resumed" in log
    reasons = {f["reason"] for f in report["faults"]}
    assert {"valve_state_silent", "vented_watchdog"} <= reasons
    # The pause was on /diagnostics too, at ERROR (the bridge silent) or WARN.
    paused = [
        status
        for array in diagnostics.messages
        for status in array.status
        if status.name.endswith("collector") and status.message.startswith("paused")
    ]
    assert paused and all(ord(status.level) >= 1 for status in paused)


def test_a_valve_board_power_cut_pauses_until_the_board_is_back(launch, probe, tmp_path):
    commands = probe.subscribe(PressureCommand, f"{NS}/pressure_command", COMMAND_QOS)
    rig = start_rig(launch, tmp_path)
    collector = rig[4]
    wait_commands(commands, 8)
    power = f"{NS}/fake_hardware/board_power"
    assert probe.call(SetBool, power, SetBool.Request(data=False)).success
    time.sleep(1.5)
    assert probe.call(SetBool, power, SetBool.Request(data=True)).success
    data, report, bag = finish(launch, tmp_path, rig)
    check_dataset(data, report, bag)
    log = collector.log()
    assert "campaign paused" in log and "device_error" in log
    assert "device_error" in {f["reason"] for f in report["faults"]}


def test_a_ten_second_mocap_dropout_pauses_and_is_redone(launch, probe: Probe, tmp_path):
    commands = probe.subscribe(PressureCommand, f"{NS}/pressure_command", COMMAND_QOS)
    clock = probe.subscribe(Clock, "/clock", 10)
    rig = start_rig(launch, tmp_path)
    collector = rig[4]
    wait_commands(commands, 8)
    dropout = f"{NS}/fake_hardware/mocap_dropout"
    assert probe.call(SetBool, dropout, SetBool.Request(data=True)).success
    began = from_stamp(clock.messages[-1].clock)
    clock.wait(lambda m: from_stamp(m.clock) >= began + 10 * S, timeout=30)
    assert probe.call(SetBool, dropout, SetBool.Request(data=False)).success
    data, report, bag = finish(launch, tmp_path, rig)
    check_dataset(data, report, bag)
    log = collector.log()
    assert "campaign paused" in log and "mocap_stale" in log
    assert "mocap_stale" in {f["reason"] for f in report["faults"]}
    assert report["failed_by_reason"]


def test_a_recorder_lost_mid_campaign_pauses_it_until_another_records(launch, probe, tmp_path):
    commands = probe.subscribe(PressureCommand, f"{NS}/pressure_command", COMMAND_QOS)
    rig = start_rig(launch, tmp_path)
    fake, recorder, bridge, mocap, collector = rig
    wait_commands(commands, 8)
    # The disk here has room: raising the recorder's floor above its free space is the
    # disk filling. The recorder finishes its bag, complete, and exits 2.
    request = SetParameters.Request(
        parameters=[Parameter("min_free_mb", Parameter.Type.DOUBLE, 1e9).to_parameter_msg()]
    )
    response = probe.call(SetParameters, f"{NS}/recorder/set_parameters", request)
    assert response.results[0].successful
    assert recorder.wait(30) == 2
    collector.wait_for_log("recorder_lost", timeout=30)
    time.sleep(0.5)  # a command sent just before the pause may still be on its way
    sent = len(commands.messages)
    time.sleep(2.0)  # 20 s of arm time: six frames' worth
    assert len(commands.messages) == sent  # none goes out unrecorded
    second = start_recorder(
        launch, tmp_path, "campaign_2", TOPICS, namespace=NS, timeout=30, use_sim_time=True
    )
    assert collector.wait(90) == 0, collector.log()
    assert second.stop() == 0
    for node in (bridge, mocap, fake):
        node.stop()
    log = collector.log()
    assert "campaign paused" in log and "waiting for a recorder named 'recorder'" in log
    assert "campaign resumed" in log
    # Every frame of the schedule once, from one bag or the other. An attempt whose end
    # came after the last look that saw the recorder was redone; the second bag's report
    # says so, and the dataset drops it from the first bag too.
    data = from_bags([tmp_path / "campaign", tmp_path / "campaign_2"], rules=RULES)
    got = data.commanded_kpa[data.valid]
    counts = [
        int((got == row).all(axis=1).sum())
        for row in Schedule(CollectionConfig(), SEED).frames(0, N)
    ]
    assert counts == [1] * N, counts
    last = [m.data for m in read_messages(tmp_path / "campaign_2", {f"{NS}/campaign_report": "r"})]
    report = json.loads(last[-1][8:].rstrip(b"\x00").decode())
    assert report["outcome"] == "complete" and report["frames"]["done"] == N
    lost = [f for f in report["faults"] if f["reason"] == "recorder_lost"]
    # Why it went, from the recorder's last status, in the report and in the first bag.
    disk = "its last status: ERROR bag finished before the disk filled: "
    assert lost and disk in lost[0]["detail"], lost
    assert "below min_free_mb 1e+09" in lost[0]["detail"]
    first = data.provenance["episodes"][0]
    assert first["recording_end"].startswith("bag finished before the disk filled: ")
    assert f"{tmp_path / 'campaign'}: the recorder ended it: bag finished" in data.summary()


def test_frame_zero_waits_until_the_recorder_records_tip_pose(launch, probe, tmp_path):
    commands = probe.subscribe(PressureCommand, f"{NS}/pressure_command", COMMAND_QOS)
    launch.node(
        "softarm_sim", "fake_hardware", namespace=NS, params={"pose_reliable": True, "seed": 2}
    )
    partial = start_recorder(
        launch,
        tmp_path,
        "partial",
        ["pressure_command", "valve_state"],
        namespace=NS,
        timeout=30,
        use_sim_time=True,
    )
    partial.wait_for_log(f"recording {NS}/valve_state", timeout=30)
    collector = launch.node(
        "softarm_ik",
        "collector",
        namespace=NS,
        # Three: the fake hardware, the recorder and this test's probe, which counts the
        # commands (with two, frame 0 could go out before the probe was matched).
        params={"use_sim_time": True, "n_frames": 5, "min_subscribers": 3, "wait_for_data": False},
    )
    # At last the recorder's tip_pose alone is missing: the recorder subscribes to
    # pressure_command only once it has discovered the collector's publisher.
    collector.wait_for_log(
        "waiting before frame 0 for: recorder 'recorder' recording tip_pose", timeout=30
    )
    time.sleep(2.0)
    assert not commands.messages  # nothing went out while tip_pose was not recorded
    # Until discovery drops the stopped recorder, the collector can count it among its
    # three subscribers and send frame 0 before it has matched the probe. (The probe's
    # subscriptions of earlier tests count too: compare, do not expect a number.)
    topic = f"{NS}/pressure_command"
    with_partial = probe.node.count_subscribers(topic)
    assert partial.stop() == 0
    wait_until(lambda: probe.node.count_subscribers(topic) < with_partial, 10, "the recorder gone")
    full = launch.node(
        "softarm_bag",
        "recorder",
        namespace=NS,
        params={
            "use_sim_time": True,
            "output_dir": str(tmp_path),
            "name": "full",
            "discovery_period_s": 0.2,
            "exclude": ["/clock"],
        },
    )
    assert collector.wait(60) == 0
    assert full.stop() == 0
    assert "frame 0 goes out" in collector.log()
    data = from_bags([tmp_path / "full"])
    assert len(data) == 5 and int(data.valid.sum()) == 5
    wait_until(lambda: len(commands.messages) == 5, 5, "five commands")
    reports = list(read_messages(tmp_path / "full", {f"{NS}/campaign_report": "r"}))
    assert reports and String  # the report went into the bag too


def test_on_fault_stop_ends_the_campaign_with_exit_2_and_how_to_resume(launch, probe, tmp_path):
    from std_srvs.srv import Trigger

    commands = probe.subscribe(PressureCommand, f"{NS}/pressure_command", COMMAND_QOS)
    _fake, recorder, _bridge, _mocap, collector = start_rig(launch, tmp_path, on_fault="stop")
    wait_commands(commands, 5)
    assert probe.call(Trigger, f"{NS}/vent", Trigger.Request()).success
    assert collector.wait(30) == 2
    log = collector.log()
    assert "campaign stopped: on_fault is stop: vented_command" in log
    said = re.search(r"campaign stopped: (.+); resume with start_frame:=\d+ redo_frames:=\[", log)
    assert said, log
    recorder.stop()
    reports = [
        m.data for m in read_messages(tmp_path / "campaign", {f"{NS}/campaign_report": "r"})
    ]
    report = json.loads(reports[-1][8:].rstrip(b"\x00").decode())
    assert report["outcome"] == "stopped" and report["resume"].startswith("start_frame:=")
    assert report["stopped_reason"] == said[1]  # the ERROR line's reason
