"""The Modbus client side against a real board on loopback: writes, faults, reconnection."""

from __future__ import annotations

import importlib.util
import time

import numpy as np
import pytest
from pymodbus.constants import ExcCodes

from harness import wait_until
from softarm_common.errors import ConfigError
from softarm_driver.valves.link import DeviceError, LinkConfig, ModbusValves, ValveLink
from softarm_driver.valves.registers import RegisterMap
from softarm_sim.valve_board import ValveBoard

MAP = RegisterMap()


def make_link(port: int, limit_kpa: float = 250.0, **overrides) -> ValveLink:
    config = LinkConfig(
        port=port,
        io_timeout_s=0.1,
        reconnect_backoff_min_s=0.02,
        reconnect_backoff_max_s=0.2,
        period_s=0.02,
        **overrides,
    )
    return ValveLink(ModbusValves(config, MAP), limit_kpa=limit_kpa).start()


@pytest.fixture
def board():
    with ValveBoard() as served:
        yield served


def test_submitted_setpoints_reach_the_registers_scaled_and_limited(board: ValveBoard) -> None:
    link = make_link(board.port, limit_kpa=100.0)
    try:
        wait_until(lambda: link.connected, what="connected")
        board.set_measured_kpa([1.0, 2.0, float("nan"), 4.0, 5.0, 6.0])
        assert link.submit(np.array([0.0, 12.34, 50.0, 99.99, 100.0, 180.0]), True, 0)
        wait_until(lambda: board.enabled() and board.setpoint_counts()[1] == 1234)
        assert board.setpoint_counts() == [0, 1234, 5000, 9999, 10000, 10000]
        wait_until(lambda: link.readback() is not None and link.readback().board_enabled)
        measured = link.readback().measured_kpa
        np.testing.assert_allclose(measured[[0, 1, 3, 4, 5]], [1, 2, 4, 5, 6])
        assert np.isnan(measured[2])
        # Disabling clears the coil and zeroes every setpoint.
        assert link.submit(np.array([50.0] * 6), False, 0)
        wait_until(lambda: not board.enabled() and board.setpoint_counts() == [0] * 6)
    finally:
        assert link.stop_and_vent()
    assert board.setpoint_counts() == [0] * 6 and not board.enabled()


def test_an_exception_response_is_a_fault_and_vents_after_reconnection(board: ValveBoard) -> None:
    link = make_link(board.port)
    try:
        wait_until(lambda: link.connected)
        link.submit(np.array([40.0] * 6), True, 0)
        wait_until(board.enabled)
        board.fail_with(ExcCodes.DEVICE_FAILURE)
        wait_until(lambda: link.fault_generation >= 1, what="fault seen")
        assert "DEVICE_FAILURE" in link.last_error
        # An output decided before the fault is refused.
        assert not link.submit(np.array([40.0] * 6), True, 0)
        board.fail_with(None)
        wait_until(lambda: link.connected, what="reconnected")
        wait_until(lambda: not board.enabled() and board.setpoint_counts() == [0] * 6)
        assert link.submit(np.array([10.0] * 6), True, link.fault_generation)
        wait_until(lambda: board.enabled() and board.setpoint_counts() == [1000] * 6)
    finally:
        link.stop_and_vent()


def test_a_late_answer_is_a_timeout_fault(board: ValveBoard) -> None:
    link = make_link(board.port)
    try:
        wait_until(lambda: link.connected)
        board.stall(0.5)
        wait_until(lambda: link.fault_generation >= 1, what="timeout seen")
        assert "No response" in link.last_error or "timeout" in link.last_error.lower()
        assert link.readback() is None
    finally:
        board.stall(0.0)
        link.stop_and_vent()


def test_a_board_lost_and_restarted_is_reconnected_vented() -> None:
    first = ValveBoard().start()
    port = first.port
    link = make_link(port)
    try:
        wait_until(lambda: link.connected)
        link.submit(np.array([60.0] * 6), True, 0)
        wait_until(lambda: first.setpoint_counts() == [6000] * 6)
        first.stop()
        wait_until(lambda: not link.connected, what="loss seen")
        generation = link.fault_generation
        assert generation >= 1
        reconnects = link.reconnects
        with ValveBoard(port=port) as second:
            wait_until(lambda: link.connected, what="reconnected")
            assert link.reconnects == reconnects + 1
            assert second.setpoint_counts() == [0] * 6 and not second.enabled()
    finally:
        link.stop_and_vent()


def test_a_board_dropping_its_enable_is_reported_once(board: ValveBoard) -> None:
    link = make_link(board.port)
    try:
        wait_until(lambda: link.connected)
        link.submit(np.array([20.0] * 6), True, 0)
        wait_until(board.enabled)
        board.drop_enable()
        wait_until(lambda: link.board_drops == 1, what="drop seen")
        assert link.fault_generation == 1 and link.connected
        time.sleep(0.1)
        assert not board.enabled(), "the link set the coil again after a board-side stop"
        assert board.setpoint_counts() == [0] * 6
    finally:
        link.stop_and_vent()


class _NeverConnects(ModbusValves):
    def __init__(self, config: LinkConfig) -> None:
        super().__init__(config, MAP)
        self.attempts: list[float] = []

    def connect(self) -> None:
        self.attempts.append(time.monotonic())
        raise DeviceError("refused")


def test_reconnection_backs_off_exponentially_up_to_the_max() -> None:
    config = LinkConfig(port=1, reconnect_backoff_min_s=0.02, reconnect_backoff_max_s=0.08)
    valves = _NeverConnects(config)
    link = ValveLink(valves, limit_kpa=250.0).start()
    wait_until(lambda: len(valves.attempts) >= 6, what="attempts")
    assert not link.stop_and_vent()
    gaps = np.diff(valves.attempts[:6])
    assert gaps[0] == pytest.approx(0.02, abs=0.015)
    assert gaps[1] == pytest.approx(0.04, abs=0.02)
    assert all(0.06 <= g <= 0.15 for g in gaps[3:])


def test_link_configuration_is_checked() -> None:
    with pytest.raises(ConfigError, match="transport"):
        LinkConfig(transport="udp")
    with pytest.raises(ConfigError, match="reconnect_backoff_min_s"):
        LinkConfig(reconnect_backoff_min_s=5.0, reconnect_backoff_max_s=1.0)


@pytest.mark.skipif(importlib.util.find_spec("serial") is not None, reason="pyserial present")
def test_rtu_without_pyserial_says_what_to_install() -> None:
    with pytest.raises(ConfigError, match="pyserial"):
        ModbusValves(LinkConfig(transport="rtu"), MAP)
