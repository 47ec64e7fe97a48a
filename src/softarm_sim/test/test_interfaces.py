"""The fake hardware's interfaces and health without ROS: the devices end over real sockets."""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest
from pymodbus.client import ModbusTcpClient

from softarm_common.health import Level
from softarm_driver.valves.safety import SafetyConfig, SafetyMachine
from softarm_mocap.vrpn import VrpnClient
from softarm_sim import SimulatedArm, SimulatorConfig
from softarm_sim.hardware import HardwareSim, PoseSample
from softarm_sim.interfaces import (
    DevicesInterface,
    HardwareInterface,
    InterfaceReport,
    hardware_health,
    safety_report,
)

S = 1_000_000_000


def gated_sim() -> tuple[HardwareSim, SafetyMachine]:
    safety = SafetyMachine(SafetyConfig(max_pressure_kpa=200.0), enabled=True)
    return HardwareSim(SimulatedArm(SimulatorConfig.default(), seed=1), safety=safety), safety


@pytest.fixture
def devices():
    sim = HardwareSim(SimulatedArm(SimulatorConfig.default(), seed=1))
    interface = DevicesInterface(sim, base_tracker="arm_base", tip_tracker="arm_tip")
    yield sim, interface
    interface.close()


def test_health_of_a_clean_lockstep_run_is_ok_with_its_counters() -> None:
    sim, safety = gated_sim()
    sim.lockstep([50.0] * 6, 3.0)
    health = hardware_health(sim, "topics", True, safety_report(safety))
    assert health.level == Level.OK
    assert health.message == "simulated arm at 4.000 s"
    values = health.values
    assert (values["interface"], values["lockstep"], values["sim_time_s"]) == (
        "topics",
        True,
        "4.000",
    )
    assert values["periods"] == 1 and values["clock_ticks"] == 6
    assert values["status"] == "OK" and values["last_rejection"] == ""
    assert values["accepted"] == 1


def test_rejected_commands_make_the_health_a_warning_that_counts_them() -> None:
    sim, safety = gated_sim()
    sim.lockstep([50.0] * 6, 3.0)
    sim.lockstep([math.nan] * 6, 3.0)
    sim.lockstep([1.0] * 5, 3.0)
    report = safety_report(safety)
    assert report.warning == "2 commands rejected"
    health = hardware_health(sim, "topics", True, report)
    assert health.level == Level.WARN
    assert health.message == "simulated arm at 10.000 s; 2 commands rejected"
    assert health.values["rejected_non_finite"] == 1
    assert health.values["last_rejection"].startswith("wrong_length")


def test_an_interface_report_adds_its_values_after_the_common_ones() -> None:
    sim = HardwareSim(SimulatedArm(SimulatorConfig.default(), seed=1))
    health = hardware_health(sim, "devices", False, InterfaceReport({"vrpn_clients": 2}))
    assert list(health.values)[-1] == "vrpn_clients" and health.level == Level.OK


def test_the_board_setpoints_reach_the_simulation_while_its_coil_is_on(devices) -> None:
    sim, interface = devices
    assert interface.description == (
        f"Modbus board on 127.0.0.1:{interface.board.port}, VRPN on 127.0.0.1:"
        f"{interface.vrpn.port} (trackers arm_base, arm_tip)"
    )
    client = ModbusTcpClient("127.0.0.1", port=interface.board.port, timeout=1.0, retries=0)
    assert client.connect()
    try:
        assert not client.write_registers(0, [10000] * 6, device_id=1).isError()
        interface.after_free_run()
        assert not sim.valve_sample().enabled  # the coil is off: vented
        assert not client.write_coil(0, True, device_id=1).isError()
        # Written during an update, a setpoint takes effect from the next one: the
        # simulation never applies it before it was written.
        sim.advance_to(sim.now_ns + S)
        assert not sim.valve_sample().enabled
        interface.after_free_run()
        sim.advance_to(sim.now_ns + 2 * S)
        np.testing.assert_allclose(sim.valve_sample().commanded_kpa, [100.0] * 6)
        interface.after_free_run()
        measured = client.read_input_registers(0, count=6, device_id=1).registers
        np.testing.assert_allclose(np.array(measured) / 100, sim.arm.measured_kpa[0], atol=0.01)
        report = interface.report()
        assert report.warning == ""
        assert report.values["board_enabled"] is True and report.values["board_writes"] >= 1
    finally:
        client.close()


def test_poses_stream_over_vrpn_in_the_world_frame_and_dropouts_do_not(devices) -> None:
    sim, interface = devices
    client = VrpnClient("127.0.0.1", interface.vrpn.port).start()
    try:
        assert interface.vrpn.wait_for_clients(1, timeout=10)
        assert interface.report().values["vrpn_clients"] == 1
        sample = sim.arm.mocap_sample()
        dropout = type(sample)(sample.position_m, sample.orientation_xyzw, np.array([False]))
        interface.publish_pose(PoseSample(sim.now_ns, dropout))
        interface.publish_pose(PoseSample(sim.now_ns, sample))
        # Held until the next update, after the /clock that covers the capture went out.
        assert not list(client.reports(timeout=0.3))
        interface.before_free_run()
        got = {}
        for report, _ in client.reports(timeout=2.0):
            got.setdefault(report.sender, []).append(report)
            if len(got) == 2:
                break
        assert sorted(got) == ["arm_base", "arm_tip"]
        assert len(got["arm_tip"]) == 1  # the dropout sent nothing
        position, _ = sim.arm.to_world(sample.position_m[0], sample.orientation_xyzw[0])
        np.testing.assert_allclose(got["arm_tip"][0].position, np.ravel(position), atol=1e-9)
    finally:
        client.stop()


def test_closing_stops_both_servers() -> None:
    sim = HardwareSim(SimulatedArm(SimulatorConfig.default(), seed=1))
    interface = DevicesInterface(sim, base_tracker="b", tip_tracker="t")
    port = interface.board.port
    interface.close()
    client = ModbusTcpClient("127.0.0.1", port=port, timeout=0.5, retries=0)
    assert not client.connect()


def test_both_interfaces_have_the_same_methods() -> None:
    pytest.importorskip("rclpy")
    from softarm_sim.fake_hardware_node import TopicsInterface

    wanted = {name for name, _ in inspect.getmembers(HardwareInterface) if name[0] != "_"}
    assert wanted == {
        "description",
        "before_free_run",
        "after_free_run",
        "publish_valve",
        "publish_pose",
        "report",
        "close",
    }
    for cls in (TopicsInterface, DevicesInterface):
        assert wanted <= set(dir(cls)), cls
    assert (TopicsInterface.name, DevicesInterface.name) == ("topics", "devices")


def test_the_boards_effector_output_grips_and_the_object_streams_over_vrpn() -> None:
    from softarm_driver.valves.registers import EffectorOutput
    from softarm_sim.payload import ObjectConfig, SimObject

    arm = SimulatedArm(SimulatorConfig.default(), seed=1)
    tip = arm.tip_position_m[0]
    thing = SimObject(ObjectConfig(tuple(tip)), arm.config.arm.gravity_direction)
    sim = HardwareSim(arm, payload=thing)
    interface = DevicesInterface(
        sim,
        base_tracker="arm_base",
        tip_tracker="arm_tip",
        effector=EffectorOutput("coil", 5),
        object_tracker="cup",
    )
    modbus = ModbusTcpClient("127.0.0.1", port=interface.board.port)
    client = VrpnClient("127.0.0.1", interface.vrpn.port).start()
    try:
        assert modbus.connect()
        assert not modbus.write_coil(5, True, device_id=1).isError()
        interface.after_free_run()
        sim.advance_to(sim.now_ns + S // 2)
        assert sim.effector_on and thing.attached  # what the board holds is the effector
        assert interface.vrpn.wait_for_clients(1, timeout=10)
        interface.publish_pose(PoseSample(sim.now_ns, arm.mocap_sample(), sim.object_pose()))
        interface.before_free_run()
        cups = []
        for report, _ in client.reports(timeout=2.0):
            if report.sender == "cup":
                cups.append(report)
                break
        assert cups, "no object body over VRPN"
        world, _ = arm.to_world(thing.position_m, thing.orientation_xyzw)
        np.testing.assert_allclose(cups[0].position, np.ravel(world), atol=1e-9)
    finally:
        client.stop()
        modbus.close()
        interface.close()
