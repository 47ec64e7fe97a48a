"""fake_hardware as a real node: lock-step clock, determinism, valve rules, devices."""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock
from std_srvs.srv import SetBool, Trigger

from harness import Probe, wait_until
from softarm_common.ros import COMMAND_QOS, POSE_QOS, STATE_QOS, from_stamp, to_stamp
from softarm_driver.valves.safety import SafetyConfig, SafetyMachine
from softarm_mocap.bodies import DEFAULT_TIP_BODY
from softarm_mocap.vrpn import VrpnClient
from softarm_msgs.msg import PressureCommand, ValveState
from softarm_sim import SimulatedArm, SimulatorConfig
from softarm_sim.hardware import HardwareSim, PoseSample, ValveSample

S = 1_000_000_000
SEED = 11
MAX_KPA = 220.0
LOCKSTEP = {
    "lockstep": True,
    "seed": SEED,
    "max_pressure_kpa": MAX_KPA,
    "pose_reliable": True,
    "lockstep_period_s": 3.0,
    "clock_step_s": 0.5,
    "state_rate_hz": 2.0,
    "pose_rate_hz": 2.0,
}


def command(values: list[float], stamp_ns: int = 0) -> PressureCommand:
    msg = PressureCommand()
    msg.header.frame_id = "softarm_base"
    msg.header.stamp = to_stamp(stamp_ns)
    msg.pressure_kpa = [float(v) for v in values]
    return msg


def offline() -> HardwareSim:
    """The same fake hardware, without ROS: lock-step must reproduce it exactly."""
    config = SimulatorConfig.default().replace(max_pressure_kpa=MAX_KPA)
    safety = SafetyMachine(SafetyConfig(max_pressure_kpa=MAX_KPA), enabled=True)
    return HardwareSim(SimulatedArm(config, seed=SEED), safety=safety)


def test_lockstep_is_one_period_per_command_and_deterministic(launch, probe: Probe) -> None:
    node = launch.node("softarm_sim", "fake_hardware", params=LOCKSTEP, namespace="/softarm")
    clock = probe.subscribe(Clock, "/clock", 10)
    states = probe.subscribe(ValveState, "/softarm/valve_state", STATE_QOS)
    poses = probe.subscribe(PoseStamped, "/softarm/tip_pose", STATE_QOS)
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics", 10)
    publisher = probe.publisher(PressureCommand, "/softarm/pressure_command", COMMAND_QOS)
    probe.wait_for_subscribers(publisher)
    clock.wait(lambda m: from_stamp(m.clock) == 1 * S)
    assert not states.messages and not poses.messages  # nothing moves before a command
    reference = offline()

    def period(values: list[float], end_ns: int) -> list:
        publisher.publish(command(values, end_ns - 3 * S))
        clock.wait(lambda m: from_stamp(m.clock) == end_ns, timeout=15)
        _, events = reference.lockstep(values, 3.0, "softarm_base")
        return events

    bend = [200.0, 0, 0, 200.0, 0, 0]
    expected = period(bend, 4 * S)
    expected += period([400.0, 0, 0, 0, 0, 0], 7 * S)
    expected += period([math.nan, 0, 0, 0, 0, 0], 10 * S)  # rejected: still one period

    # The clock held at 10 s and never went past a period's end.
    time.sleep(0.3)
    ticks = sorted({from_stamp(m.clock) for m in clock.messages})
    assert ticks == [S + k * S // 2 for k in range(19)]
    assert max(from_stamp(m.clock) for m in clock.messages) == 10 * S

    expected_states = [e for e in expected if isinstance(e, ValveSample)]
    expected_poses = [e for e in expected if isinstance(e, PoseSample) and e.sample.valid[0]]
    got_states = states.wait_for(count=len(expected_states), timeout=10)
    got_poses = poses.wait_for(count=len(expected_poses), timeout=10)
    assert len(got_states) == 18
    for got, want in zip(got_states, expected_states, strict=True):
        assert from_stamp(got.header.stamp) == want.stamp_ns
        assert list(got.commanded_kpa) == want.commanded_kpa.tolist()
        assert list(got.measured_kpa) == want.measured_kpa.tolist()  # same seed, same data
        assert got.status == ValveState.OK and got.enabled
    # The clipped command is what valve_state reports; the rejected one kept it.
    assert list(got_states[11].commanded_kpa) == [MAX_KPA, 0, 0, 0, 0, 0]
    assert list(got_states[17].commanded_kpa) == [MAX_KPA, 0, 0, 0, 0, 0]
    for got, want in zip(got_poses, expected_poses, strict=True):
        assert from_stamp(got.header.stamp) == want.stamp_ns
        assert got.header.frame_id == "softarm_base"
        p = got.pose.position
        assert [p.x, p.y, p.z] == want.sample.position_m[0].tolist()
    # Actuators a sit at +x: pressurising them bends the tip towards -x.
    after_bend = [g for g in got_poses if from_stamp(g.header.stamp) <= 4 * S]
    assert after_bend[-1].pose.position.x < -0.05

    diagnostics.wait(
        lambda m: any(
            kv.key == "rejected_non_finite" and kv.value == "1" for kv in m.status[0].values
        )
    )
    assert "rejected pressure_command: non_finite" in node.log()

    # Vent: zero at once (time does not move), until the next valid command.
    states.clear()
    response = probe.call(Trigger, "/softarm/vent", Trigger.Request())
    assert response.success
    vented = states.wait(lambda m: m.status == ValveState.VENTED_COMMAND)
    assert list(vented.commanded_kpa) == [0.0] * 6 and from_stamp(vented.header.stamp) == 10 * S
    # Disabled, a command still covers a period but nothing is applied: the chambers empty.
    assert probe.call(SetBool, "/softarm/enable", SetBool.Request(data=False)).success
    publisher.publish(command(bend, 10 * S))
    clock.wait(lambda m: from_stamp(m.clock) == 13 * S, timeout=15)
    last = states.wait(lambda m: from_stamp(m.header.stamp) == 13 * S)
    assert not last.enabled and list(last.commanded_kpa) == [0.0] * 6
    assert max(abs(v) for v in last.measured_kpa) < 3.0
    assert node.stop() == 0
    # On the way out it says it vented, while ROS still worked.
    goodbye = states.wait(lambda m: m.detail == "vented on shutdown")
    assert goodbye.status == ValveState.VENTED_COMMAND and not goodbye.enabled


def test_lockstep_effector_carries_the_object_and_drops_it_where_released(
    launch, probe: Probe
) -> None:
    from softarm_msgs.msg import EffectorState

    rest = SimulatedArm(SimulatorConfig.default(), seed=SEED).tip_position_m[0]
    start = rest + np.array([0.0, 0.005, 0.0])  # 5 mm above the resting tip
    params = {
        **LOCKSTEP,
        "effector_kind": "suction",
        "object_present": True,
        "object_position_m": start.tolist(),
    }
    launch.node("softarm_sim", "fake_hardware", params=params, namespace="/grip")
    clock = probe.subscribe(Clock, "/clock", 10)
    objects = probe.subscribe(PoseStamped, "/grip/object_pose", STATE_QOS)
    tips = probe.subscribe(PoseStamped, "/grip/tip_pose", STATE_QOS)
    effector = probe.subscribe(EffectorState, "/grip/effector_state", STATE_QOS)
    publisher = probe.publisher(PressureCommand, "/grip/pressure_command", COMMAND_QOS)
    probe.wait_for_subscribers(publisher)
    clock.wait(lambda m: from_stamp(m.clock) == 1 * S)

    def position(msg: PoseStamped) -> np.ndarray:
        p = msg.pose.position
        return np.array([p.x, p.y, p.z])

    grip = probe.call(SetBool, "/grip/effector", SetBool.Request(data=True))
    assert grip.success, grip.message
    effector.wait(lambda m: m.commanded_on and m.output_on and m.kind == "suction")
    np.testing.assert_allclose(position(objects.wait()), start)  # taken where it stood
    publisher.publish(command([200.0, 0, 0, 200.0, 0, 0], 1 * S))
    clock.wait(lambda m: from_stamp(m.clock) == 4 * S, timeout=15)
    carried = objects.wait(lambda m: from_stamp(m.header.stamp) == 4 * S)
    tip = tips.wait(lambda m: from_stamp(m.header.stamp) == 4 * S)
    assert np.linalg.norm(position(carried) - position(tip)) < 0.007  # 5 mm, plus mocap noise
    assert np.linalg.norm(position(carried) - start) > 0.04  # carried centimetres away

    objects.clear()
    release = probe.call(SetBool, "/grip/effector", SetBool.Request(data=False))
    assert release.success, release.message
    landed = position(objects.wait())
    assert landed[[0, 2]] == pytest.approx(position(carried)[[0, 2]])  # straight down (-y)
    assert landed[1] == pytest.approx(start[1])  # to the height it was picked up from
    publisher.publish(command([0.0] * 6, 4 * S))  # the arm goes back; the object stays
    clock.wait(lambda m: from_stamp(m.clock) == 7 * S, timeout=15)
    final = objects.wait(lambda m: from_stamp(m.header.stamp) == 7 * S)
    np.testing.assert_allclose(position(final), landed)
    assert (
        np.linalg.norm(position(tips.wait(lambda m: from_stamp(m.header.stamp) == 7 * S)) - landed)
        > 0.03
    )


def test_free_run_advances_the_clock_and_the_watchdog_vents_in_sim_time(
    launch, probe: Probe
) -> None:
    params = {
        "lockstep": False,
        "real_time_factor": 10.0,
        "command_timeout_s": 4.0,
        "state_rate_hz": 5.0,
        "start_time_s": 100.0,
    }
    launch.node("softarm_sim", "fake_hardware", params=params, namespace="/free")
    clock = probe.subscribe(Clock, "/clock", 10)
    states = probe.subscribe(ValveState, "/free/valve_state", STATE_QOS)
    publisher = probe.publisher(PressureCommand, "/free/pressure_command", COMMAND_QOS)
    probe.wait_for_subscribers(publisher)
    first = clock.wait(lambda m: from_stamp(m.clock) >= 100 * S)
    later = clock.wait(lambda m: from_stamp(m.clock) >= from_stamp(first.clock) + 2 * S)
    assert later  # the clock runs without commands
    publisher.publish(command([0, 150, 0, 0, 0, 0]))
    states.wait(lambda m: m.commanded_kpa[1] == 150.0 and m.measured_kpa[1] > 140)
    on = next(m for m in states.messages if m.commanded_kpa[1] == 150.0)
    # No command for 4 s of sim time (0.4 s of wall time at 10x): vented by the watchdog.
    vented = states.wait(lambda m: m.status == ValveState.VENTED_WATCHDOG, timeout=10)
    assert list(vented.commanded_kpa) == [0.0] * 6 and not vented.enabled
    # The first sample showing the command is at most one sample after it arrived.
    after = from_stamp(vented.header.stamp) - from_stamp(on.header.stamp)
    assert 3.7 * S <= after <= 4.7 * S, after / S


def test_devices_serve_a_modbus_board_and_vrpn(launch, probe: Probe) -> None:
    from pymodbus.client import ModbusTcpClient

    params = {"interface": "devices", "real_time_factor": 5.0, "pose_rate_hz": 20.0}
    node = launch.node("softarm_sim", "fake_hardware", params=params, namespace="/dev")
    log = node.wait_for_log("VRPN on")
    modbus_port, vrpn_port = (
        int(p) for p in re.search(r"127\.0\.0\.1:(\d+), VRPN on 127\.0\.0\.1:(\d+)", log).groups()
    )
    clock = probe.subscribe(Clock, "/clock", 10)
    clock.wait(lambda m: from_stamp(m.clock) > 2 * S)
    with VrpnClient("127.0.0.1", vrpn_port) as vrpn:
        tips = []
        deadline = time.monotonic() + 10
        for report, _ in vrpn.reports(timeout=5):
            if report.sender == DEFAULT_TIP_BODY:
                tips.append(report.position)
            if len(tips) >= 3 or time.monotonic() > deadline:
                break
        assert tips, "no tip reports over VRPN"
        straight = np.array(tips[-1])

        modbus = ModbusTcpClient("127.0.0.1", port=modbus_port)
        assert modbus.connect()
        try:
            modbus.write_registers(0, [20000, 0, 0, 20000, 0, 0], device_id=1)
            modbus.write_coil(0, True, device_id=1)

            def measured() -> list[int]:
                return modbus.read_input_registers(0, count=6, device_id=1).registers

            wait_until(lambda: measured()[0] > 19000, 15, "chamber pressure over Modbus")
            assert measured()[1] < 500
        finally:
            modbus.close()
        time.sleep(1.0)  # 5 s of sim time: the arm settles towards its bent shape
        mark_ns = time.time_ns()
        bent = None
        for report, arrival_ns in vrpn.reports(timeout=5):
            if report.sender == DEFAULT_TIP_BODY and arrival_ns > mark_ns:
                bent = np.array(report.position)
                break
        assert bent is not None
    # The tip moved by centimetres in the world (bending away from actuators a).
    assert np.linalg.norm(bent - straight) > 0.05


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"command_timeout_s": 2.0}, "must exceed lockstep_period_s"),
        ({"max_pressure_kpa": 300.0}, "max_pressure_kpa"),
    ],
)
def test_bad_parameters_fail_at_start(launch, params: dict, message: str) -> None:
    node = launch.node("softarm_sim", "fake_hardware", params=params, namespace="/bad")
    assert node.wait(20) == 2
    assert message in node.log()


def test_valve_bridge_and_mocap_node_run_unchanged_against_the_devices(
    launch, probe: Probe
) -> None:
    params = {"interface": "devices", "real_time_factor": 2.0, "pose_rate_hz": 100.0}
    fake = launch.node("softarm_sim", "fake_hardware", params=params, namespace="/rig")
    log = fake.wait_for_log("VRPN on")
    modbus_port, vrpn_port = (
        int(p) for p in re.search(r"127\.0\.0\.1:(\d+), VRPN on 127\.0\.0\.1:(\d+)", log).groups()
    )
    launch.node(
        "softarm_driver",
        "valve_bridge",
        # The fake board shares its process with the simulated arm at twice real time:
        # on a crowded CI machine it once answered later than the default 0.1 s, and the
        # bridge rightly vented until enable. 0.5 s, as sim_devices_tracking.yaml has.
        params={"port": modbus_port, "start_enabled": True, "io_timeout_s": 0.5},
        namespace="/softarm",
    )
    launch.node(
        "softarm_mocap",
        "mocap_node",
        params={
            "port": vrpn_port,
            "expected_rate_hz": 0.0,
            "publish_world_poses": True,
            "use_sim_time": True,
        },
        namespace="/softarm",
    )
    states = probe.subscribe(ValveState, "/softarm/valve_state", STATE_QOS)
    poses = probe.subscribe(PoseStamped, "/softarm/tip_pose", POSE_QOS)
    bodies = probe.subscribe(PoseStamped, "/softarm/bodies/arm_tip", POSE_QOS)
    rest = poses.wait(timeout=20)
    # Resting, the tip sags under gravity (-y of softarm_base): the frames line up.
    assert abs(rest.pose.position.x) < 0.01 and -0.03 < rest.pose.position.y < -0.005
    assert rest.pose.position.z == pytest.approx(0.3, abs=0.01)
    publisher = probe.publisher(PressureCommand, "/softarm/pressure_command", COMMAND_QOS)
    probe.wait_for_subscribers(publisher)
    bend = [200.0, 0, 0, 200.0, 0, 0]
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        publisher.publish(command(bend))
        if any(m.measured_kpa[0] > 190 for m in states.messages):
            break
        time.sleep(0.1)
    state = states.wait(lambda m: m.measured_kpa[0] > 190)
    assert list(state.commanded_kpa) == bend and state.status == ValveState.OK
    assert state.measured_kpa[1] < 5  # the sensors of the board, through the bridge
    bent = poses.wait(lambda m: m.pose.position.x < -0.08, timeout=20)
    assert bent.header.frame_id == "softarm_base"

    # mocap_node stamps a pose with the server's (simulated) capture time on its own
    # clock: never earlier than the capture, or a scored step would take a pose that
    # already answers the next command. A /clock every 0.5 s of sim time, and frames
    # sent before the /clock of their capture time, once stamped them 0.5 s early.
    with VrpnClient("127.0.0.1", vrpn_port) as vrpn:
        captured = []
        for report, _ in vrpn.reports(timeout=5):
            if report.sender == DEFAULT_TIP_BODY:
                captured.append(report)
            if len(captured) >= 100:
                break
    last = captured[-1].server_time_s
    bodies.wait(lambda m: from_stamp(m.header.stamp) / S > last + 0.2, timeout=10)
    stamped = {
        (m.pose.position.x, m.pose.position.y, m.pose.position.z): from_stamp(m.header.stamp) / S
        for m in bodies.messages
    }
    offsets = [stamped[r.position] - r.server_time_s for r in captured if r.position in stamped]
    # The poses come best effort at 200 Hz of wall time: a loaded probe misses some
    # (CI once matched 45 of 100).
    assert len(offsets) >= 20, len(offsets)
    # At 2x a free-running update is 0.04 s of sim time; a report waits at most one.
    assert min(offsets) > -0.1 and max(offsets) < 0.2, (min(offsets), max(offsets))
