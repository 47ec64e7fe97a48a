"""The in-process valve board: the register map served over real Modbus TCP on loopback."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymodbus.client import ModbusTcpClient
from pymodbus.constants import ExcCodes
from pymodbus.exceptions import ConnectionException

from softarm_common.errors import ConfigError
from softarm_driver.valves.registers import RegisterMap
from softarm_sim import valve_board
from softarm_sim.valve_board import ValveBoard


@pytest.fixture
def board():
    with ValveBoard() as served:
        yield served


@pytest.fixture
def client(board: ValveBoard):
    bare = ModbusTcpClient("127.0.0.1", port=board.port, timeout=1.0, retries=0)
    assert bare.connect()
    yield bare
    bare.close()


def test_port_zero_picks_a_free_port_and_two_boards_coexist(board: ValveBoard) -> None:
    with ValveBoard() as other:
        assert board.port > 0 and other.port > 0 and board.port != other.port


def test_setpoints_coil_and_measurements_cross_the_wire_scaled(
    board: ValveBoard, client: ModbusTcpClient
) -> None:
    assert not board.enabled()
    assert not client.write_registers(0, [0, 1, 1250, 9999, 20000, 25000], device_id=1).isError()
    np.testing.assert_allclose(board.setpoints_kpa(), [0, 0.01, 12.5, 99.99, 200, 250])
    assert board.wait_for_setpoints([0, 1, 1250, 9999, 20000, 25000], timeout=0.0)
    assert not board.wait_for_setpoints([0] * 6, timeout=0.05)
    # Vented while the coil is off: nothing reaches the valves.
    np.testing.assert_array_equal(board.applied_kpa(), np.zeros(6))
    assert not client.write_coil(0, True, device_id=1).isError()
    assert board.enabled()
    np.testing.assert_allclose(board.applied_kpa(), board.setpoints_kpa())
    assert client.read_holding_registers(0, count=6, device_id=1).registers[5] == 25000

    board.set_measured_kpa([1.5, 0.0, math.nan, 250.0, -3.0, 99.994])
    registers = client.read_input_registers(0, count=6, device_id=1).registers
    assert registers == [150, 0, 0xFFFF, 25000, 0, 9999]
    assert client.read_coils(0, count=1, device_id=1).bits[0] is True

    board.drop_enable()
    assert client.read_coils(0, count=1, device_id=1).bits[0] is False
    assert not board.enabled()


def test_the_write_history_keeps_only_the_newest_writes(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stand-in board in a ten-hour run must not hold every write it served."""
    monkeypatch.setattr(valve_board, "HISTORY_WRITES", 3)
    with ValveBoard() as board:
        bare = ModbusTcpClient("127.0.0.1", port=board.port, timeout=1.0, retries=0)
        assert bare.connect()
        for k in range(5):
            assert not bare.write_registers(0, [k] * 6, device_id=1).isError()
        bare.close()
        assert board.write_history() == [(2,) * 6, (3,) * 6, (4,) * 6]
        assert board.write_count == 5


def test_a_configured_map_is_served_where_it_says() -> None:
    mapping = RegisterMap(unit_id=7, setpoint_address=40, measured_address=100, enable_coil=3)
    with ValveBoard(mapping) as board:
        bare = ModbusTcpClient("127.0.0.1", port=board.port, timeout=1.0, retries=0)
        try:
            assert not bare.write_registers(40, [100] * 6, device_id=7).isError()
            assert not bare.write_coil(3, True, device_id=7).isError()
            np.testing.assert_allclose(board.setpoints_kpa(), [1.0] * 6)
            assert board.enabled()
            # Address 0 is not a setpoint on this board: an exception response.
            reply = bare.write_registers(0, [1] * 6, device_id=7)
            assert reply.isError() and reply.exception_code == ExcCodes.ILLEGAL_ADDRESS
        finally:
            bare.close()


def test_injected_faults_and_stop(board: ValveBoard, client: ModbusTcpClient) -> None:
    board.fail_with(ExcCodes.DEVICE_FAILURE)
    reply = client.read_input_registers(0, count=6, device_id=1)
    assert reply.isError() and reply.exception_code == ExcCodes.DEVICE_FAILURE
    board.fail_with(None)
    assert not client.read_input_registers(0, count=6, device_id=1).isError()
    board.stop()
    with pytest.raises(ConnectionException):
        client.read_input_registers(0, count=6, device_id=1)
    assert not client.connect()


def test_only_loopback_is_served() -> None:
    with pytest.raises(ConfigError, match="loopback"):
        ValveBoard(host="0.0.0.0")
