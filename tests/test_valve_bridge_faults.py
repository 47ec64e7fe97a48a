"""Fault injection: the real valve bridge process against live boards that misbehave.

Boards are the ``fake_valve_board`` process (its ``inject_fault`` parameter set at
run time, or the process stopped with SIGSTOP) or a ``ValveBoard`` in this
process, over Modbus TCP or RTU on a null modem.
"""

from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import StoragePlugin, Writer
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import SetBool
from test_valve_bridge import (
    NS,
    command,
    connected,
    diagnostics_value,
    free_port,
    registers,
    start_bridge,
)

from bagmaker import STRING, TYPESTORE, qos, string_cdr, wire
from harness import Probe, executable, wait_until
from softarm_common.ros import COMMAND_QOS, STATE_QOS
from softarm_msgs.msg import PressureCommand, ValveState
from softarm_sim.valve_board import NullModem, ValveBoard


@pytest.fixture
def board():
    with ValveBoard() as served:
        yield served


@pytest.fixture(scope="module")
def io(probe: Probe):
    """The probe's publisher and subscriptions on the bridge's topics."""
    return {
        "command": probe.publisher(PressureCommand, f"{NS}/pressure_command", COMMAND_QOS),
        "state": probe.subscribe(ValveState, f"{NS}/valve_state", STATE_QOS),
        "diagnostics": probe.subscribe(DiagnosticArray, "/diagnostics", 10),
        "clock": probe.publisher(Clock, "/clock", 10),
    }


def now_ns(probe: Probe) -> int:
    return probe.node.get_clock().now().nanoseconds


def fake_board(launch, port: int):
    fake = launch.node("softarm_sim", "fake_valve_board", params={"port": port})
    fake.wait_for_log("serving Modbus TCP")
    return fake


def inject(probe: Probe, fault: str) -> None:
    request = SetParameters.Request(
        parameters=[Parameter("inject_fault", Parameter.Type.STRING, fault).to_parameter_msg()]
    )
    reply = probe.call(SetParameters, "/fake_valve_board/set_parameters", request)
    assert reply.results[0].successful, reply.results[0].reason


def test_a_malformed_frame_from_the_board_ends_vented_with_device_error_and_a_log_line(
    launch, probe: Probe, io
) -> None:
    port = free_port()
    fake = fake_board(launch, port)
    bridge = start_bridge(launch, port, io, start_enabled=True)
    probe.wait_for_subscribers(io["command"])
    connected(io)
    io["command"].publish(command([100.0] * 6))
    wait_until(lambda: registers(port) == ([10000] * 6, True), 15, "pressurised")
    inject(probe, "malformed_coil_reply")
    failed = io["state"].wait(lambda m: m.status == ValveState.DEVICE_ERROR, timeout=10)
    assert not failed.enabled and list(failed.commanded_kpa) == [0.0] * 6
    assert "malformed reply" in failed.detail
    assert "DEVICE_ERROR (vented)" in bridge.wait_for_log("malformed reply")
    inject(probe, "none")
    wait_until(lambda: registers(port) == ([0] * 6, False), 10, "vented at the board")
    # Still latched: nothing resumes until a person enables.
    io["command"].publish(command([100.0] * 6))
    time.sleep(0.3)
    assert registers(port) == ([0] * 6, False)
    assert probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True)).success
    io["command"].publish(command([20.0] * 6))
    wait_until(lambda: registers(port) == ([2000] * 6, True), 10, "recovered")
    assert fake.alive()


def test_a_board_that_stops_answering_without_closing_the_socket(launch, probe: Probe, io) -> None:
    port = free_port()
    fake = fake_board(launch, port)
    bridge = start_bridge(launch, port, io, start_enabled=True)
    probe.wait_for_subscribers(io["command"])
    connected(io)
    io["command"].publish(command([60.0] * 6))
    wait_until(lambda: registers(port) == ([6000] * 6, True), 15, "pressurised")
    io["state"].clear()
    fake.send(signal.SIGSTOP)  # the socket stays open; nothing answers
    try:
        stopped = time.monotonic()
        lost = io["state"].wait(lambda m: m.status == ValveState.DEVICE_ERROR, timeout=10)
        assert time.monotonic() - stopped < 3.0
        assert not lost.enabled and all(math.isnan(v) for v in lost.measured_kpa)
        assert "No response" in lost.detail or "not connected" in lost.detail
        refused = probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True))
        assert not refused.success
    finally:
        fake.send(signal.SIGCONT)
    # The board answers again: the vent the bridge kept writing reaches it.
    wait_until(lambda: registers(port) == ([0] * 6, False), 15, "vented after SIGCONT")
    assert "DEVICE_ERROR" in bridge.log()


def test_a_command_stamped_older_than_max_command_age_is_rejected_and_reported(
    launch, probe: Probe, io, board: ValveBoard
) -> None:
    bridge = start_bridge(
        launch, board.port, io, start_enabled=True, max_command_age_s=0.5, command_timeout_s=2.0
    )
    probe.wait_for_subscribers(io["command"])
    connected(io)
    io["command"].publish(command([15.0] * 6, stamp_ns=now_ns(probe)))
    wait_until(lambda: board.setpoint_counts() == [1500] * 6, 10)
    # A replay: yesterday's stamps. Rejected, counted, shown; the registers keep 15 kPa.
    replay_ns = now_ns(probe) - 86_400 * 1_000_000_000
    for k in range(20):
        io["command"].publish(command([200.0] * 6, stamp_ns=replay_ns + k * 10_000_000))
        time.sleep(0.02)
    assert diagnostics_value(io, "rejected_stale_stamp", lambda v: v == "20") == "20"
    state = io["state"].wait(lambda m: "rejected for their stamp" in m.detail)
    assert "max_command_age_s=0.5" in state.detail
    assert board.setpoint_counts() == [1500] * 6
    assert "stale_stamp" in bridge.log()
    # Replayed commands do not feed the watchdog.
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        io["command"].publish(command([200.0] * 6, stamp_ns=replay_ns))
        time.sleep(0.1)
    assert io["state"].wait(lambda m: m.status == ValveState.VENTED_WATCHDOG, timeout=5)
    assert board.setpoint_counts() == [0] * 6 and not board.enabled()


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"counts_per_kpa": 262.0}, "disagrees with the board's full scale"),
        ({"full_scale_counts": 65535, "full_scale_kpa": 250.0}, "disagrees"),
        ({"unit_id": 0}, "unit_id"),
    ],
)
def test_a_scaling_mismatch_or_broadcast_unit_is_refused_at_start(
    launch, io, board: ValveBoard, params: dict, message: str
) -> None:
    bridge = start_bridge(launch, board.port, io, start_enabled=True, **params)
    assert bridge.wait(20) == 2
    assert message in bridge.log()
    assert board.write_count == 0 and not board.enabled()


def test_measured_pressure_above_the_ceiling_vents_and_latches(
    launch, probe: Probe, io, board: ValveBoard
) -> None:
    bridge = start_bridge(launch, board.port, io, start_enabled=True)
    probe.wait_for_subscribers(io["command"])
    connected(io)
    board.set_measured_kpa([100.0] * 6)
    io["command"].publish(command([100.0] * 6))
    wait_until(lambda: board.setpoint_counts() == [10000] * 6 and board.enabled(), 10)
    board.set_measured_kpa([600.0] * 6)  # the sensors say 600 kPa: believe the worst
    failed = io["state"].wait(lambda m: m.status == ValveState.DEVICE_ERROR, timeout=10)
    assert "overpressure" in failed.detail and not failed.enabled
    wait_until(lambda: board.setpoint_counts() == [0] * 6 and not board.enabled(), 10)
    assert "DEVICE_ERROR (vented)" in bridge.wait_for_log("board reports overpressure")
    # Enabling while the board still reads 600 kPa faults again at once.
    assert probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True)).success
    io["command"].publish(command([100.0] * 6))
    io["state"].clear()
    io["state"].wait(lambda m: m.status == ValveState.DEVICE_ERROR, timeout=10)
    time.sleep(0.3)
    assert not board.enabled()


def test_rtu_bridge_over_a_null_modem_behaves_as_over_tcp(launch, probe: Probe, io) -> None:
    with NullModem() as modem:
        board = ValveBoard(transport="rtu", serial_port=modem.board_port).start()
        try:
            bridge = launch.node(
                "softarm_driver",
                "valve_bridge",
                params={
                    "transport": "rtu",
                    "serial_port": modem.client_port,
                    "baudrate": 115200,
                    "rate_hz": 20.0,
                    "slew_rate_kpa_per_s": 1.0e6,
                    "io_timeout_s": 0.3,
                    "reconnect_backoff_min_s": 0.05,
                    "reconnect_backoff_max_s": 0.2,
                    "start_enabled": True,
                    "max_pressure_kpa": 200.0,
                },
                namespace=NS,
            )
            io["state"].clear()
            probe.wait_for_subscribers(io["command"])
            connected(io)
            io["command"].publish(command([10.0, 20.5, 0.0, 199.99, 300.0, -5.0]))
            wait_until(lambda: board.setpoint_counts() == [1000, 2050, 0, 19999, 20000, 0], 10)
            assert board.enabled()
            # The board goes away: DEVICE_ERROR; it comes back: vented until enabled.
            board.stop()
            io["state"].wait(lambda m: m.status == ValveState.DEVICE_ERROR, timeout=10)
            board = ValveBoard(transport="rtu", serial_port=modem.board_port).start()
            diagnostics_value(io, "connected", lambda v: v == "True", timeout=15)
            wait_until(lambda: board.setpoint_counts() == [0] * 6 and not board.enabled(), 10)
            # A restarted RTU board may answer a request left on the line: a fault or two
            # until the line is clean, so enable as an operator would, until it takes.
            wait_until(
                lambda: probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True)).success,
                15,
                "enabled again",
            )
            io["command"].publish(command([40.0] * 6))
            wait_until(lambda: board.setpoint_counts() == [4000] * 6 and board.enabled(), 10)
            assert bridge.stop(signal.SIGINT) == 0
            assert board.setpoint_counts() == [0] * 6 and not board.enabled()
            assert "vented on shutdown" in bridge.log_path.read_text()
        finally:
            board.stop()


def write_command_bag(path: Path, count: int) -> Path:
    """A bag of ``count`` pressure commands (stamped a day ago) and as many chatter lines."""
    day_ago_ns = time.time_ns() - 86_400 * 1_000_000_000
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        commands = writer.add_connection(
            f"{NS}/pressure_command",
            "softarm_msgs/msg/PressureCommand",
            typestore=TYPESTORE,
            offered_qos_profiles=[qos()],
        )
        chatter = writer.add_connection(
            "/chatter", STRING, typestore=TYPESTORE, offered_qos_profiles=[qos()]
        )
        for i in range(count):
            stamp = day_ago_ns + i * 20_000_000
            raw = serialize_message(command([120.0] * 6, stamp_ns=stamp))
            writer.write(commands, stamp, wire(raw))
            writer.write(chatter, stamp + 1, string_cdr(f"line {i}"))
    return path


def test_a_replayed_bag_cannot_actuate(tmp_path: Path, launch, probe: Probe, io, board) -> None:
    bag = write_command_bag(tmp_path / "session", 10)
    start_bridge(launch, board.port, io, start_enabled=True)
    probe.wait_for_subscribers(io["command"])
    connected(io)
    heard = probe.subscribe(PressureCommand, f"{NS}/pressure_command", COMMAND_QOS)
    chatter = probe.subscribe(String, "/chatter", 10)

    def play(*options: str):
        return launch.command(
            [str(executable("softarm_tools", "softarm")), "bag", "play", str(bag), *options]
        )

    player = play("--wait-for-subscribers")
    assert player.wait(30) == 0
    out = player.log()
    assert "pressure_command [softarm_msgs/msg/PressureCommand] is not played" in out
    assert "--allow-actuation" in out and "Played 10 messages" in out
    chatter.wait_for(count=10, timeout=10)
    assert heard.messages == [] and board.write_count > 0 and not any(board.setpoint_counts())
    # Allowed, the commands go out, and the bridge still refuses them: a day old.
    # The gate sees our publisher match the bridge; on a loaded machine the bridge can
    # take a while longer to match it back, and takes nothing till then: a play whose
    # first commands it missed is played again, until it has judged at least ten.
    rejected = 0
    for _ in range(5):
        allowed = play("--wait-for-subscribers", "--delay", "1.0", "--allow-actuation")
        assert allowed.wait(30) == 0 and "Played 20 messages" in allowed.log()
        try:
            rejected = int(diagnostics_value(io, "rejected_stale_stamp", lambda v: int(v) >= 10))
        except TimeoutError:
            continue
        break
    heard.wait_for(count=10, timeout=10)
    assert rejected >= 10
    assert not any(board.setpoint_counts())
