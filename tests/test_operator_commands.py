"""softarm service / param / node / valves / mocap check against live nodes and servers.

Every command runs as its own process, as an operator would run it, against a
valve bridge on a Modbus board in this process, a test node with a writable
parameter, or a VRPN server streaming two bodies.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml

from harness import executable, wait_until
from softarm_mocap.vrpn import VrpnServer
from softarm_sim.valve_board import ValveBoard

NODES = Path(__file__).parent / "nodes"
NS = "/softarm"
BRIDGE = {
    "rate_hz": 50.0,
    "slew_rate_kpa_per_s": 1.0e6,
    "io_timeout_s": 0.2,
    "reconnect_backoff_min_s": 0.05,
    "reconnect_backoff_max_s": 0.2,
}


def softarm(launch, *args: str, timeout: float = 40.0) -> tuple[int, str]:
    """Run one softarm command to its end; its exit code and everything it printed."""
    process = launch.command([str(executable("softarm_tools", "softarm")), *args])
    return process.wait(timeout), process.log()


@pytest.fixture
def board() -> Iterator[ValveBoard]:
    with ValveBoard() as served:
        yield served


def start_bridge(launch, port: int):
    bridge = launch.node(
        "softarm_driver", "valve_bridge", params={**BRIDGE, "port": port}, namespace=NS
    )
    bridge.wait_for_log("valve bridge to", timeout=20)
    return bridge


def test_valves_enable_vent_disable_and_status(launch, board: ValveBoard) -> None:
    start_bridge(launch, board.port)
    board.set_measured_kpa([1.5, float("nan"), 0.0, 12.34, 0.0, 0.0])
    wait_until(lambda: board.write_count > 0, 20, "the bridge writes to the board")

    code, log = softarm(launch, "valves", "status")
    assert code == 0, log
    assert "valves vented (disabled), status VENTED_COMMAND" in log
    rows = {line.split()[0]: line.split()[1:] for line in log.splitlines()[2:8]}
    assert rows["s1_a"] == ["0.00", "1.50"] and rows["s1_b"] == ["0.00", "-"]
    assert rows["s2_a"] == ["0.00", "12.34"]

    code, log = softarm(launch, "valves", "enable")
    assert code == 0, log
    assert log.startswith("enable: done")
    assert "valves ENABLED, status OK" in log

    code, log = softarm(launch, "valves", "vent")
    assert code == 0, log
    assert log.startswith("vent: done")
    assert "valves vented (disabled), status VENTED_COMMAND (vented on request" in log
    assert not board.enabled() and board.setpoint_counts() == [0] * 6

    code, log = softarm(launch, "valves", "enable")
    assert code == 0 and "valves ENABLED" in log, log
    code, log = softarm(launch, "valves", "disable")
    assert code == 0, log
    assert "valves vented (disabled), status VENTED_COMMAND (disabled on request" in log


def test_valves_refused_absent_and_misused(launch, board: ValveBoard) -> None:
    # A bridge whose board is not there refuses to enable, with its reason: exit 1.
    port = board.port
    board.stop()
    start_bridge(launch, port)
    code, log = softarm(launch, "valves", "enable")
    assert code == 1, log
    assert log.startswith("enable: REFUSED") and "not connected" in log
    assert "valves vented (disabled)" in log
    # No bridge in that namespace: one line naming the service, exit 2.
    code, log = softarm(launch, "valves", "vent", "--namespace", "/elsewhere", "--timeout", "1")
    assert code == 2, log
    assert log.strip().splitlines() == [
        "softarm: error: vent: no valve bridge answered on /elsewhere/vent (service "
        "/elsewhere/vent: no server answered in 1 s); is valve_bridge running in namespace "
        "/elsewhere (--namespace)?"
    ]
    code, log = softarm(launch, "valves", "open")
    assert code == 2 and "invalid choice: 'open'" in log


def test_an_enable_sent_but_not_answered_says_it_may_still_take_effect(launch) -> None:
    # A namespace of its own: a bridge an earlier test stopped can still be known to
    # discovery for a while, and a client that sees it ready would send to it alone.
    # Eight seconds to find the service on a loaded machine (a CI run under load took
    # more than three), and as long for an answer that comes only after fifteen.
    server = launch.script(NODES / "slow_enable.py", "15", namespace="/slow_bridge")
    server.wait_for_log("slow enable ready")
    code, log = softarm(
        launch, "valves", "enable", "--namespace", "/slow_bridge", "--timeout", "8"
    )
    assert code == 2, log
    assert "the request was sent: it may still carry it out" in log, log
    assert "the valves may still enable: check with `softarm valves status`" in log
    assert "no valve bridge answered" not in log
    server.wait_for_log("request taken: True")


def test_service_call_enables_and_vents_the_bridge(launch, board: ValveBoard) -> None:
    start_bridge(launch, board.port)
    code, log = softarm(
        launch, "service", "call", f"{NS}/enable", "std_srvs/srv/SetBool", "{data: true}"
    )
    assert code == 0, log
    answer = yaml.safe_load(log)
    assert answer["success"] is True and "enabled" in answer["message"]

    code, log = softarm(launch, "service", "call", f"{NS}/vent", "std_srvs/srv/Trigger")
    assert code == 0, log
    assert yaml.safe_load(log)["success"] is True
    code, log = softarm(launch, "valves", "status")
    assert "VENTED_COMMAND (vented on request" in log, log

    code, log = softarm(
        launch, "service", "call", f"{NS}/enable", "std_srvs/srv/SetBool", "{data: 1}"
    )
    assert code == 2 and "field data: expected true or false, got 1" in log, log
    code, log = softarm(
        launch, "service", "call", "/nobody/enable", "std_srvs/srv/SetBool", "--timeout", "0.5"
    )
    assert code == 2, log
    assert "service /nobody/enable: no server answered in 0.5 s" in log


def test_param_get_set_describe_and_read_only_refused(launch, board: ValveBoard) -> None:
    holder = launch.script(NODES / "param_holder.py", namespace="/t")
    holder.wait_for_log("holding parameters")
    node = "/t/param_holder"

    code, log = softarm(launch, "param", "list", node)
    assert code == 0, log
    assert {"gain", "mode", "limits", "use_sim_time"} <= set(log.split())
    code, log = softarm(launch, "param", "get", node, "gain")
    assert (code, log.strip()) == (0, "Double value is: 1.5")
    # An integer for a double parameter is taken as the double it means.
    code, log = softarm(launch, "param", "set", node, "gain", "3")
    assert (code, log.strip()) == (0, "Set parameter successful")
    code, log = softarm(launch, "param", "get", node, "gain")
    assert (code, log.strip()) == (0, "Double value is: 3.0")
    code, log = softarm(launch, "param", "set", node, "limits", "[4, 5]")
    assert code == 0, log
    code, log = softarm(launch, "param", "get", node, "limits")
    assert log.strip() == "Integer values are: [4, 5]"

    code, log = softarm(launch, "param", "set", node, "gain", "30")
    assert code == 2 and "refused gain = 30" in log and "out of range" in log, log
    code, log = softarm(launch, "param", "set", node, "mode", "y_up")
    assert code == 2, log
    assert "refused mode = y_up: Trying to set a read-only parameter: mode." in log
    code, log = softarm(launch, "param", "get", node, "mode")
    assert log.strip() == "String value is: z_up"

    # The real bridge: its parameters carry description, range and read-only.
    start_bridge(launch, board.port)
    bridge = f"{NS}/valve_bridge"
    code, log = softarm(launch, "param", "describe", bridge, "max_pressure_kpa")
    assert code == 0, log
    assert "Type: double" in log and "Read only: true" in log
    assert "Min value: 0.0" in log and "Max value: 250.0" in log
    assert "Highest setpoint ever applied" in log
    code, log = softarm(launch, "param", "set", bridge, "max_pressure_kpa", "100")
    assert code == 2 and "read-only" in log, log
    code, log = softarm(launch, "param", "get", bridge, "max_pressure_kpa")
    assert log.strip() == "Double value is: 250.0"
    code, log = softarm(launch, "param", "get", bridge, "no_such_parameter")
    assert code == 2 and "has no parameter 'no_such_parameter'" in log


def test_node_and_service_list_see_a_started_node(launch) -> None:
    holder = launch.script(NODES / "param_holder.py", namespace="/t")
    holder.wait_for_log("holding parameters")
    code, log = softarm(launch, "node", "list")
    assert code == 0, log
    assert "/t/param_holder" in log.splitlines()
    assert not any(line.startswith("/_softarm_node") for line in log.splitlines())
    code, log = softarm(launch, "service", "list", "-t")
    assert code == 0, log
    assert "/t/param_holder/set_parameters [rcl_interfaces/srv/SetParameters]" in log


@pytest.fixture
def arm_stream() -> Iterator[callable]:
    """A VRPN server streaming arm_base and arm_tip 0.3 m apart, in units the test picks."""
    server = VrpnServer(port=0).start()
    stop = threading.Event()
    units = {"per_metre": 1.0}

    def stream() -> None:
        while not stop.wait(0.01):
            k = units["per_metre"]
            server.publish("arm_base", [0.1 * k, 0.2 * k, 1.0 * k], [0, 0, 0, 1])
            server.publish("arm_tip", [0.1 * k, 0.2 * k, 0.7 * k], [0, 0, 0, 1])

    thread = threading.Thread(target=stream, daemon=True)
    thread.start()

    def use(per_metre: float) -> int:
        units["per_metre"] = per_metre
        return server.port

    yield use
    stop.set()
    thread.join(5)
    server.stop()


def verdict(log: str) -> str:
    return next(line for line in log.splitlines() if line.startswith("verdict: "))


def test_mocap_check_in_millimetres_and_in_metres(launch, arm_stream) -> None:
    port = str(arm_stream(1000.0))  # millimetres, as XINGYING sends by default
    code, log = softarm(launch, "mocap", "check", "--port", port, "--seconds", "1")
    assert code == 1, log
    assert verdict(log).startswith(
        "verdict: positions look like millimetres: set position_scale: 0.001"
    )
    assert "base-to-tip arm_base -> arm_tip: 300.0000 m" in log
    rates = {line.split()[0]: float(line.split()[2]) for line in log.splitlines()[3:5]}
    assert set(rates) == {"arm_base", "arm_tip"}
    assert all(40 < rate < 130 for rate in rates.values()), log

    code, log = softarm(
        launch, "mocap", "check", "--port", port, "--seconds", "1", "--position-scale", "0.001"
    )
    assert code == 0, log
    assert verdict(log).startswith("verdict: plausible: base-to-tip 0.300 m")

    arm_stream(1.0)  # now metres, but the node still set for millimetres
    code, log = softarm(
        launch, "mocap", "check", "--port", port, "--seconds", "1", "--position-scale", "0.001"
    )
    assert code == 1, log
    assert verdict(log).startswith("verdict: positions look like metres: set position_scale: 1 ")
    code, log = softarm(
        launch, "mocap", "check", "--port", port, "--seconds", "1", "--up-axis", "y"
    )
    assert code == 0 and "plausible" in verdict(log), log
    # Y-up: the server's (0.1, 0.2, 0.7) is world (0.1, -0.7, 0.2).
    tip = next(line for line in log.splitlines() if line.startswith("arm_tip"))
    assert tip.split()[3:6] == ["0.1000", "-0.7000", "0.2000"], log

    code, log = softarm(
        launch, "mocap", "check", "--port", port, "--seconds", "1", "--tip", "Wand"
    )
    assert code == 1 and "no valid pose of 'Wand'" in verdict(log), log


def test_mocap_check_without_a_server(launch) -> None:
    with VrpnServer(port=0) as server:
        port = str(server.port)
    code, log = softarm(launch, "mocap", "check", "--port", port, "--seconds", "0.5")
    assert code == 1, log
    assert verdict(log).startswith(f"verdict: no VRPN server at 127.0.0.1:{port}")
