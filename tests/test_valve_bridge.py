"""The real valve bridge process against a real Modbus TCP board on loopback.

The board is either a ``ValveBoard`` in this process (so the test reads the
registers and sets the sensors directly) or the ``fake_valve_board``
executable (the simulated arm behind it, killed and restarted mid-run).
"""

from __future__ import annotations

import math
import signal
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from pymodbus.client import ModbusTcpClient
from pymodbus.constants import ExcCodes
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger

from harness import Probe, wait_until
from softarm_common.ros import COMMAND_QOS, STATE_QOS, to_stamp
from softarm_msgs.msg import PressureCommand, ValveState
from softarm_sim.valve_board import ValveBoard

NS = "/softarm"
BRIDGE = {
    "rate_hz": 50.0,
    "slew_rate_kpa_per_s": 1.0e6,
    "io_timeout_s": 0.2,
    "reconnect_backoff_min_s": 0.05,
    "reconnect_backoff_max_s": 0.2,
}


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


def start_bridge(launch, port: int, io, **params):
    """Start a bridge; forget what an earlier test's bridge published."""
    io["state"].clear()
    io["diagnostics"].clear()
    return launch.node(
        "softarm_driver",
        "valve_bridge",
        params={**BRIDGE, "port": port, **params},
        namespace=NS,
    )


def command(values, frame: str = "softarm_base", stamp_ns: int = 0) -> PressureCommand:
    msg = PressureCommand()
    msg.header.frame_id = frame
    msg.header.stamp = to_stamp(stamp_ns)
    msg.pressure_kpa = [float(v) for v in values]
    return msg


def connected(io) -> None:
    """Wait for the bridge to be connected and enabled (start_enabled: at connection)."""
    io["state"].wait(lambda m: m.enabled, timeout=30)


def diagnostics_value(io, key: str, predicate, timeout: float = 10.0) -> str:
    def find(message):
        for status in message.status:
            if status.name.endswith("valve_bridge"):
                values = {kv.key: kv.value for kv in status.values}
                if key in values and predicate(values[key]):
                    return True
        return False

    try:
        message = io["diagnostics"].wait(find, timeout=timeout)
    except TimeoutError as error:
        seen = [
            kv.value
            for m in io["diagnostics"].messages
            for status in m.status
            if status.name.endswith("valve_bridge")
            for kv in status.values
            if kv.key == key
        ]
        raise TimeoutError(f"{error}; {key} was {seen[-5:]}") from None
    return next(
        kv.value
        for status in message.status
        if status.name.endswith("valve_bridge")
        for kv in status.values
        if kv.key == key
    )


@pytest.mark.parametrize("executor", ["single", "events"])
def test_commands_reach_the_registers_scaled_and_limited_and_feedback_returns(
    launch, probe: Probe, io, board: ValveBoard, executor: str
) -> None:
    from softarm_msgs.msg import EffectorState

    # No end effector (the default): valve states, and no effector_state stream.
    effector_states = probe.subscribe(EffectorState, f"{NS}/effector_state", STATE_QOS)
    bridge = start_bridge(
        launch, board.port, io, start_enabled=True, max_pressure_kpa=200.0, executor=executor
    )
    probe.wait_for_subscribers(io["command"])
    connected(io)
    # Sensors that agree with the command (within pressure_tolerance_kpa); one has none.
    board.set_measured_kpa([9.5, math.nan, 0.0, 199.99, 190.34, 0.25])
    io["command"].publish(command([10.0, 20.5, 0.0, 199.99, 300.0, -5.0]))
    wait_until(lambda: board.setpoint_counts() == [1000, 2050, 0, 19999, 20000, 0], 10)
    assert board.enabled()
    state = io["state"].wait(lambda m: m.commanded_kpa[4] == 200.0 and m.measured_kpa[0] == 9.5)
    assert state.status == ValveState.OK and state.enabled
    assert list(state.commanded_kpa) == pytest.approx([10.0, 20.5, 0.0, 199.99, 200.0, 0.0])
    assert math.isnan(state.measured_kpa[1])
    assert list(state.measured_kpa[2:]) == pytest.approx([0.0, 199.99, 190.34, 0.25])
    board.set_measured_kpa([math.nan] * 6)  # no sensors from here on: nothing to disagree

    # Garbage is rejected and counted, the last valid command stays in the registers.
    writes = board.write_count
    io["command"].publish(command([math.nan, 1, 1, 1, 1, 1]))
    io["command"].publish(command([1, 1, 1, 1, 1, math.inf]))
    io["command"].publish(command([50.0] * 6, frame="world"))
    assert diagnostics_value(io, "rejected_non_finite", lambda v: v == "2") == "2"
    assert diagnostics_value(io, "rejected_unknown_frame", lambda v: v == "1") == "1"
    wait_until(lambda: board.write_count > writes + 5, 10, "writes continue")
    assert board.setpoint_counts() == [1000, 2050, 0, 19999, 20000, 0]
    assert "rejected pressure_command" in bridge.log()

    # The vent service zeroes everything and latches: a command does not resume, enable does.
    reply = probe.call(Trigger, f"{NS}/vent", Trigger.Request())
    assert reply.success and "latched" in reply.message
    wait_until(lambda: board.setpoint_counts() == [0] * 6 and not board.enabled(), 10)
    io["state"].wait(lambda m: m.status == ValveState.VENTED_COMMAND and not m.enabled)
    io["command"].publish(command([5.0] * 6, frame=""))
    time.sleep(0.3)
    assert board.setpoint_counts() == [0] * 6 and not board.enabled()
    assert "VENTED_COMMAND (vented): vented on request" in bridge.log()
    assert probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True)).success
    io["command"].publish(command([5.0] * 6, frame=""))
    wait_until(lambda: board.setpoint_counts() == [500] * 6 and board.enabled(), 10)

    # Disabling vents until enabled again, and enabling waits for a fresh command.
    assert probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=False)).success
    wait_until(lambda: not board.enabled() and board.setpoint_counts() == [0] * 6, 10)
    io["command"].publish(command([7.0] * 6))
    time.sleep(0.3)
    assert board.setpoint_counts() == [0] * 6
    assert probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True)).success
    io["state"].wait(lambda m: m.status == ValveState.OK and m.enabled)
    assert board.setpoint_counts() == [0] * 6
    io["command"].publish(command([8.0] * 6))
    wait_until(lambda: board.setpoint_counts() == [800] * 6 and board.enabled(), 10)
    assert bridge.stop(signal.SIGINT) == 0
    assert board.setpoint_counts() == [0] * 6 and not board.enabled()
    assert len(io["state"].messages) > 20 and effector_states.messages == []


def stamp_ns(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def test_watchdog_vents_on_time_in_simulated_time(launch, probe: Probe, io, board) -> None:
    bridge = start_bridge(
        launch, board.port, io, use_sim_time=True, start_enabled=True, command_timeout_s=3.0
    )
    clock_pub = io["clock"]
    probe.wait_for_subscribers(clock_pub)
    probe.wait_for_subscribers(io["command"])
    period_ns = 100_000_000  # arm time runs faster than the wall here

    def advance_to(t_ns: int) -> ValveState:
        """Publish /clock = t_ns and wait for the bridge's valve_state of that instant."""
        clock_pub.publish(Clock(clock=to_stamp(t_ns)))
        return io["state"].wait(lambda m: stamp_ns(m) >= t_ns, timeout=10)

    io["state"].clear()
    now_ns = 1_000_000_000
    wait_until(
        lambda: (
            any(m.enabled for m in io["state"].messages) or advance_to_quiet(clock_pub, now_ns)
        ),
        30,
    )
    io["command"].publish(command([30.0] * 6, stamp_ns=now_ns))
    # Taken at the held instant; with no simulated time passing, the slew limit holds it.
    diagnostics_value(io, "accepted", lambda v: v == "1")
    assert board.setpoint_counts() == [0] * 6
    commanded_ns = now_ns
    for t_ns in range(commanded_ns + period_ns, commanded_ns + 3_000_000_000, period_ns):
        state = advance_to(t_ns)
        assert state.status == ValveState.OK, (t_ns - commanded_ns, state.detail)
    assert board.enabled() and board.setpoint_counts() == [3000] * 6
    # Past the timeout in arm time (far less wall time has passed): vented.
    vented = advance_to(commanded_ns + 3_000_000_000 + period_ns)
    assert vented.status == ValveState.VENTED_WATCHDOG
    assert not vented.enabled and list(vented.commanded_kpa) == [0.0] * 6
    assert "of arm time (command_timeout_s=3.0)" in vented.detail
    wait_until(lambda: board.setpoint_counts() == [0] * 6 and not board.enabled(), 10)
    assert "VENTED_WATCHDOG (vented): watchdog: no valid command" in bridge.log()
    # A new command alone does not resume: re-enable first.
    io["command"].publish(command([30.0] * 6, stamp_ns=commanded_ns + 3_100_000_000))
    advance_to(commanded_ns + 3_200_000_000)
    time.sleep(0.3)
    assert board.setpoint_counts() == [0] * 6 and not board.enabled()

    # Arm time held, wall time passing: the steady-clock watchdog trips all the same.
    assert probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True)).success
    held_ns = commanded_ns + 3_300_000_000
    advance_to(held_ns)
    io["command"].publish(command([20.0] * 6, stamp_ns=held_ns))
    advance_to(held_ns + period_ns)
    wait_until(lambda: board.setpoint_counts() == [2000] * 6, 10)
    io["state"].clear()
    held = io["state"].wait(lambda m: m.status == ValveState.VENTED_WATCHDOG, timeout=10)
    assert "of arm time" not in held.detail and "command_timeout_s=3.0" in held.detail
    assert stamp_ns(held) == held_ns + period_ns


def test_use_sim_time_cannot_change_under_a_running_bridge(launch, probe: Probe, io, board):
    start_bridge(launch, board.port, io, start_enabled=True)
    connected(io)
    request = SetParameters.Request(
        parameters=[Parameter("use_sim_time", Parameter.Type.BOOL, True).to_parameter_msg()]
    )
    reply = probe.call(SetParameters, f"{NS}/valve_bridge/set_parameters", request)
    assert not reply.results[0].successful
    assert "cannot change under a running valve bridge" in reply.results[0].reason
    io["command"].publish(command([12.0] * 6))
    wait_until(lambda: board.setpoint_counts() == [1200] * 6, 10)


def test_before_the_clock_starts_a_simulated_bridge_neither_enables_nor_takes_commands(
    launch, probe: Probe, io, board
) -> None:
    start_bridge(launch, board.port, io, use_sim_time=True, start_enabled=True)
    probe.wait_for_subscribers(io["command"])
    waiting = io["state"].wait(lambda m: "waiting for /clock" in m.detail, timeout=30)
    assert not waiting.enabled

    # Published until counted: the subscription may match a moment after valve_state shows.
    def counted() -> bool:
        io["command"].publish(command([50.0] * 6))
        try:
            diagnostics_value(io, "rejected_clock_not_started", lambda v: v != "0", timeout=1.5)
        except TimeoutError:
            return False
        return True

    wait_until(counted, 20, "a command rejected before the clock")
    refused = probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True))
    assert not refused.success and "/clock has not started" in refused.message
    assert board.setpoint_counts() == [0] * 6 and not board.enabled()
    # The clock starts: start_enabled takes effect, and only a command from now on counts.
    clock_pub = io["clock"]
    probe.wait_for_subscribers(clock_pub)
    started = io["state"]
    wait_until(
        lambda: (
            any(m.enabled for m in started.messages) or advance_to_quiet(clock_pub, 5_000_000_000)
        ),
        30,
    )
    assert board.setpoint_counts() == [0] * 6
    io["command"].publish(command([50.0] * 6, stamp_ns=5_000_000_000))
    for k in range(1, 20):
        advance_to_quiet(clock_pub, 5_000_000_000 + k * 50_000_000)
    wait_until(lambda: board.setpoint_counts() == [5000] * 6 and board.enabled(), 10)


def advance_to_quiet(clock_pub, t_ns: int) -> bool:
    """Publish /clock (until the bridge starts publishing in simulated time)."""
    clock_pub.publish(Clock(clock=to_stamp(t_ns)))
    time.sleep(0.05)
    return False


def free_port() -> int:
    with ValveBoard() as probe_board:
        return probe_board.port


def registers(port: int) -> tuple[list[int], bool]:
    bare = ModbusTcpClient("127.0.0.1", port=port, timeout=1.0, retries=0)
    try:
        assert bare.connect()
        setpoints = bare.read_holding_registers(0, count=6, device_id=1).registers
        coil = bare.read_coils(0, count=1, device_id=1).bits[0]
        return list(setpoints), bool(coil)
    finally:
        bare.close()


def test_a_board_killed_and_restarted_gives_device_error_then_recovery(
    launch, probe: Probe, io
) -> None:
    port = free_port()
    fake = launch.node("softarm_sim", "fake_valve_board", params={"port": port})
    fake.wait_for_log("serving Modbus TCP")
    bridge = start_bridge(launch, port, io, start_enabled=True)
    probe.wait_for_subscribers(io["command"])
    connected(io)
    io["command"].publish(command([120.0, 0, 0, 0, 0, 60.0]))
    # Feedback from the simulated arm: chamber pressure rises toward the command.
    rising = io["state"].wait(lambda m: m.measured_kpa[0] > 30.0, timeout=15)
    assert rising.status == ValveState.OK and rising.commanded_kpa[0] == 120.0
    assert registers(port) == ([12000, 0, 0, 0, 0, 6000], True)

    fake.process.kill()
    fake.process.wait(5)
    lost = io["state"].wait(lambda m: m.status == ValveState.DEVICE_ERROR, timeout=10)
    assert not lost.enabled and list(lost.commanded_kpa) == [0.0] * 6
    assert all(math.isnan(v) for v in lost.measured_kpa)
    # Enabling while the board is gone is refused with the reason.
    refused = probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True))
    assert not refused.success and "not connected" in refused.message
    io["command"].publish(command([100.0] * 6))

    launch.node("softarm_sim", "fake_valve_board", params={"port": port}).wait_for_log(
        "serving Modbus TCP"
    )
    diagnostics_value(io, "connected", lambda v: v == "True", timeout=15)
    # Reconnected, but vented until a person enables again.
    time.sleep(0.3)
    assert registers(port) == ([0] * 6, False)
    state = io["state"].wait(lambda m: m.status == ValveState.DEVICE_ERROR)
    assert not state.enabled
    assert probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True)).success
    io["command"].publish(command([40.0] * 6))
    wait_until(lambda: registers(port) == ([4000] * 6, True), 10, "recovered")
    io["state"].wait(lambda m: m.status == ValveState.OK and m.commanded_kpa[0] == 40.0)
    assert "DEVICE_ERROR" in bridge.log()


def test_sigterm_leaves_the_registers_at_zero_and_the_coil_off(launch, probe, io, board) -> None:
    bridge = start_bridge(launch, board.port, io, start_enabled=True)
    probe.wait_for_subscribers(io["command"])
    connected(io)
    io["command"].publish(command([200.0] * 6))
    wait_until(lambda: board.setpoint_counts() == [20000] * 6 and board.enabled(), 10)
    io["state"].clear()
    assert bridge.stop(signal.SIGTERM) == 0
    assert board.setpoint_counts() == [0] * 6 and not board.enabled()
    assert "vented on shutdown" in bridge.log_path.read_text()
    last = io["state"].wait(lambda m: m.status == ValveState.VENTED_COMMAND, timeout=5)
    assert "shutdown" in last.detail


def test_parameters_out_of_range_are_refused_by_name(launch, io, board) -> None:
    bridge = start_bridge(launch, board.port, io, max_pressure_kpa=300.0)
    assert bridge.wait(20) == 2
    assert "max_pressure_kpa" in bridge.log()
    assert board.setpoint_counts() == [0] * 6


def test_board_side_estop_and_exception_responses_vent_until_reenabled(
    launch, probe: Probe, io, board: ValveBoard
) -> None:
    start_bridge(launch, board.port, io, start_enabled=True)
    probe.wait_for_subscribers(io["command"])
    connected(io)
    io["command"].publish(command([50.0] * 6))
    wait_until(lambda: board.setpoint_counts() == [5000] * 6 and board.enabled(), 10)

    # The board's own e-stop clears its coil: the bridge must not set it again.
    board.drop_enable()
    stopped = io["state"].wait(lambda m: m.status == ValveState.ESTOP)
    assert not stopped.enabled and list(stopped.commanded_kpa) == [0.0] * 6
    wait_until(lambda: board.setpoint_counts() == [0] * 6, 10)
    io["command"].publish(command([50.0] * 6))
    time.sleep(0.3)
    assert not board.enabled() and board.setpoint_counts() == [0] * 6
    assert probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True)).success
    io["command"].publish(command([25.0] * 6))
    wait_until(lambda: board.setpoint_counts() == [2500] * 6 and board.enabled(), 10)

    # An exception response is a device fault, named in the status detail.
    board.fail_with(ExcCodes.DEVICE_FAILURE)
    failed = io["state"].wait(lambda m: m.status == ValveState.DEVICE_ERROR)
    assert "DEVICE_FAILURE" in failed.detail and not failed.enabled
    board.fail_with(None)
    wait_until(lambda: board.setpoint_counts() == [0] * 6 and not board.enabled(), 10)
    assert probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True)).success
    io["command"].publish(command([10.0] * 6))
    wait_until(lambda: board.setpoint_counts() == [1000] * 6 and board.enabled(), 10)


def test_start_enabled_waits_for_the_board(launch, probe: Probe, io) -> None:
    port = free_port()
    start_bridge(launch, port, io, start_enabled=True)
    probe.wait_for_subscribers(io["command"])
    waiting = io["state"].wait(lambda m: True, timeout=30)
    assert not waiting.enabled and waiting.status == ValveState.VENTED_COMMAND
    io["command"].publish(command([90.0] * 6))
    with ValveBoard(port=port) as board:
        io["state"].wait(lambda m: m.enabled and m.status == ValveState.OK, timeout=15)
        # The command from before the connection is not applied.
        assert board.setpoint_counts() == [0] * 6
        io["command"].publish(command([9.0] * 6))
        wait_until(lambda: board.setpoint_counts() == [900] * 6 and board.enabled(), 10)


def test_the_effector_service_drives_the_boards_output_and_a_vent_releases_it(
    launch, probe: Probe, io
) -> None:
    from softarm_driver.valves.registers import EffectorOutput
    from softarm_msgs.msg import EffectorState

    effector_states = probe.subscribe(EffectorState, f"{NS}/effector_state", STATE_QOS)
    with ValveBoard(effector=EffectorOutput("coil", 2)) as board:
        bridge = start_bridge(
            launch,
            board.port,
            io,
            start_enabled=True,
            effector_kind="magnet",
            effector_address=2,
            effector_on_fault="release",
        )
        connected(io)
        off = effector_states.wait(lambda m: m.kind == "magnet" and not m.output_on)
        assert off.fault_rule == "release" and not off.commanded_on
        grip = probe.call(SetBool, f"{NS}/effector", SetBool.Request(data=True))
        assert grip.success, grip.message
        wait_until(board.effector_on, 10, "the effector coil set")
        assert board.enabled()  # coil 2 is not the enable coil 0
        on = effector_states.wait(lambda m: m.commanded_on and m.output_on)
        assert "gripping on request" in on.detail
        diagnostics_value(io, "effector_output_on", lambda v: v == "on")

        assert probe.call(Trigger, f"{NS}/vent", Trigger.Request()).success
        wait_until(lambda: not board.effector_on(), 10, "released by the vent")
        effector_states.wait(
            lambda m: (
                not (m.commanded_on or m.output_on)
                and "released by a vent (effector_on_fault release): VENTED_COMMAND" in m.detail
            )
        )
        refused = probe.call(SetBool, f"{NS}/effector", SetBool.Request(data=True))
        assert not refused.success and "call enable first" in refused.message
        assert bridge.stop() == 0
        assert not board.effector_on()
