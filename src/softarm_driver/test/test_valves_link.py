"""The Modbus client side against a real board on loopback: writes, faults, reconnection."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from pymodbus.constants import ExcCodes

from harness import wait_until
from softarm_common.errors import ConfigError
from softarm_driver.valves.link import (
    MAX_BLOCKED_WORKERS,
    DeviceError,
    LinkConfig,
    ModbusValves,
    ValveLink,
)
from softarm_driver.valves.registers import RegisterMap
from softarm_sim.valve_board import NullModem, ValveBoard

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


class _Throws(ModbusValves):
    """Raises an unexpected exception (not a DeviceError) from one request, ``times`` times."""

    def __init__(self, config: LinkConfig, times: int) -> None:
        super().__init__(config, MAP)
        self.times = times

    def read_measured(self) -> list[int]:
        if self.times > 0:
            self.times -= 1
            raise RuntimeError("injected: decoder bug")
        return super().read_measured()


def test_any_exception_in_the_worker_is_a_fault_with_its_traceback_and_it_recovers(
    board: ValveBoard,
) -> None:
    config = LinkConfig(
        port=board.port, io_timeout_s=0.1, reconnect_backoff_min_s=0.02, period_s=0.02
    )
    valves = _Throws(config, times=0)
    link = ValveLink(valves, limit_kpa=250.0).start()
    try:
        wait_until(lambda: link.connected)
        link.submit(np.array([40.0] * 6), True, 0)
        wait_until(board.enabled)
        valves.times = 3
        wait_until(lambda: link.fault_generation >= 1, what="fault seen")
        assert "link thread: RuntimeError: injected: decoder bug" in link.last_error
        assert "Traceback" in link.last_traceback and "read_measured" in link.last_traceback
        assert link.alive, "the worker must survive any exception"
        wait_until(lambda: link.connected and link.fault_generation >= 3, what="reconnected")
        wait_until(lambda: not board.enabled() and board.setpoint_counts() == [0] * 6)
    finally:
        assert link.stop_and_vent()


def test_a_malformed_coil_reply_is_a_fault_not_a_dead_thread(board: ValveBoard) -> None:
    link = make_link(board.port)
    try:
        wait_until(lambda: link.connected)
        link.submit(np.array([100.0] * 6), True, 0)
        wait_until(lambda: board.enabled() and board.setpoint_counts() == [10000] * 6)
        board.malform_coil_reply()
        wait_until(lambda: link.fault_generation >= 1, what="fault seen")
        assert "malformed reply" in link.last_error and link.alive
        # The vent is written before the coil is read: the board is vented all the same.
        wait_until(lambda: not board.enabled() and board.setpoint_counts() == [0] * 6)
        board.malform_coil_reply(False)
        wait_until(lambda: link.connected, what="reconnected")
    finally:
        assert link.stop_and_vent()


def test_a_vent_the_board_did_not_take_is_a_fault(board: ValveBoard) -> None:
    link = make_link(board.port)
    try:
        wait_until(lambda: link.connected)
        link.submit(np.array([60.0] * 6), True, 0)
        wait_until(lambda: board.enabled() and board.setpoint_counts() == [6000] * 6)
        board.freeze_outputs()
        faults = link.fault_generation
        link.submit(np.zeros(6), False, faults)
        wait_until(lambda: link.fault_generation > faults, what="vent not confirmed")
        assert "vent not confirmed: the board reads back coil on" in link.last_error
        board.freeze_outputs(False)
        wait_until(lambda: link.connected and not board.enabled(), what="vented")
    finally:
        assert link.stop_and_vent()
    assert board.setpoint_counts() == [0] * 6


def test_every_count_is_checked_on_the_boards_scale_before_it_is_written(
    board: ValveBoard,
) -> None:
    # A link whose conversion has gone wrong: the check before the write stops it.
    class _BadMap(RegisterMap):
        def kpa_to_counts(self, kpa, limit_kpa):
            return [30000] * 6

    config = LinkConfig(port=board.port, io_timeout_s=0.1, period_s=0.02)
    link = ValveLink(ModbusValves(config, _BadMap()), limit_kpa=250.0).start()
    try:
        wait_until(lambda: link.connected)
        link.submit(np.array([10.0] * 6), True, 0)
        wait_until(lambda: link.fault_generation >= 1, what="refused")
        assert "above the 250.0 kPa limit" in link.last_error
        assert 30000 not in [c for write in board.write_history() for c in write]
    finally:
        link.stop_and_vent()


class _Blocks(ModbusValves):
    """A request that never returns while ``block`` is set (a wedged driver)."""

    def __init__(self, config: LinkConfig) -> None:
        super().__init__(config, MAP)
        self.block = threading.Event()
        self.release = threading.Event()

    def read_measured(self) -> list[int]:
        if self.block.is_set():
            self.release.wait(30)
        return super().read_measured()


def test_a_stuck_worker_is_seen_and_the_board_vented_through_a_connection_of_its_own(
    board: ValveBoard,
) -> None:
    config = LinkConfig(port=board.port, io_timeout_s=0.05, period_s=0.02)
    valves = _Blocks(config)
    link = ValveLink(valves, limit_kpa=250.0).start()
    try:
        wait_until(lambda: link.connected)
        link.submit(np.array([30.0] * 6), True, 0)
        wait_until(board.enabled)
        valves.block.set()
        wait_until(lambda: link.last_cycle_age_s() > link.stale_after_s, what="stale")
        assert link.connected and link.alive  # from its own view, nothing is wrong
        link.declare_fault("stuck")
        assert link.emergency_vent()
        assert not board.enabled() and board.setpoint_counts() == [0] * 6
        assert not link.submit(np.array([30.0] * 6), True, 0)  # decided before the fault
    finally:
        valves.release.set()
        link.stop_and_vent()


class _WedgedThenWatched(ModbusValves):
    """Once ``wedge`` is set, a request wedged until released; records what it does after.

    With ``fail``, the released request fails (a half-open socket finally reset).
    """

    def __init__(self, config: LinkConfig, fail: bool) -> None:
        super().__init__(config, MAP)
        self.fail = fail
        self.wedge = threading.Event()
        self.wedged = threading.Event()
        self.release = threading.Event()
        self.after_release: list[str] = []
        self.closed_after_release = threading.Event()

    def read_measured(self) -> list[int]:
        if self.wedge.is_set() and not self.wedged.is_set():
            self.wedged.set()
            self.release.wait(30)
            if self.fail:
                raise DeviceError("injected: connection reset by peer")
        return super().read_measured()

    def _call(self, what: str, request, *args, **kwargs):
        if self.release.is_set():
            self.after_release.append(what)
        return super()._call(what, request, *args, **kwargs)

    def close(self) -> None:
        if self.release.is_set():
            self.closed_after_release.set()
        super().close()


@pytest.mark.parametrize("fail", [False, True], ids=["answered", "failed"])
def test_a_wedged_worker_is_replaced_and_when_its_request_returns_it_does_nothing(
    board: ValveBoard, fail: bool
) -> None:
    config = LinkConfig(port=board.port, io_timeout_s=0.05, period_s=0.02)
    valves = _WedgedThenWatched(config, fail)
    link = ValveLink(valves, limit_kpa=250.0).start()
    try:
        wait_until(lambda: link.connected)
        stuck = link._worker.thread
        assert link.submit(np.array([30.0] * 6), True, 0)
        wait_until(lambda: board.enabled() and board.setpoint_counts() == [3000] * 6)
        valves.wedge.set()
        wait_until(valves.wedged.is_set, what="wedged")
        wait_until(lambda: link.last_cycle_age_s() > link.stale_after_s, what="stale")
        assert link.connected and link.alive
        link.declare_fault("stuck")
        assert link.emergency_vent()
        assert link.replace()
        assert link.replacements == 1 and link.blocked_workers == 1
        assert link.alive and link._worker.valves is not valves
        wait_until(lambda: link.connected, what="the new worker connected")
        assert not board.enabled() and board.setpoint_counts() == [0] * 6  # vented until
        generation = link.fault_generation
        assert link.submit(np.array([50.0] * 6), True, generation)
        wait_until(lambda: board.enabled() and board.setpoint_counts() == [5000] * 6)
        assert stuck.is_alive(), "the old thread is still wedged"
        cycles = link.cycles
        valves.release.set()
        wait_until(lambda: not stuck.is_alive(), what="the old thread ended")
        assert link.blocked_workers == 0
        # Nothing after the request it was wedged in: no write, not even a vent.
        assert valves.after_release == ([] if fail else ["reading measured pressures"])
        assert valves.closed_after_release.is_set()
        assert link.fault_generation == generation and link.connected
        assert link.last_error == "stuck" and link.last_traceback == ""
        wait_until(lambda: link.cycles > cycles + 2, what="the new worker still cycles")
        assert board.enabled() and board.setpoint_counts() == [5000] * 6
        assert link.readback().board_enabled
        np.testing.assert_allclose(link.readback().written_kpa, [50.0] * 6)
    finally:
        valves.release.set()
        assert link.stop_and_vent()
    assert not board.enabled() and board.setpoint_counts() == [0] * 6


def test_replacements_stop_while_too_many_replaced_workers_are_still_blocked(
    board: ValveBoard, monkeypatch: pytest.MonkeyPatch
) -> None:
    release = threading.Event()
    wedged: list[str] = []
    read_measured = ModbusValves.read_measured

    def wedges_every_connection(valves: ModbusValves) -> list[int]:
        if wedge.is_set():
            wedged.append(threading.current_thread().name)
            release.wait(30)
        return read_measured(valves)

    wedge = threading.Event()
    monkeypatch.setattr(ModbusValves, "read_measured", wedges_every_connection)
    config = LinkConfig(port=board.port, io_timeout_s=0.05, period_s=0.02)
    link = ValveLink(ModbusValves(config, MAP), limit_kpa=250.0).start()
    try:
        wait_until(lambda: link.connected)
        assert link.submit(np.array([30.0] * 6), True, 0)
        wait_until(board.enabled)
        wedge.set()
        wait_until(lambda: len(wedged) == 1, what="the first worker wedged")
        for n in range(1, MAX_BLOCKED_WORKERS + 1):
            link.declare_fault(f"stuck {n}")
            assert link.emergency_vent()
            assert link.replace()
            # Each new worker wedges in the first cycle of its new connection.
            wait_until(lambda n=n: len(wedged) == n + 1, what=f"replacement {n} wedged")
        assert link.blocked_workers == MAX_BLOCKED_WORKERS
        link.declare_fault("stuck again")
        assert link.emergency_vent()
        current = link._worker
        assert not link.replace(), "a fifth wedged connection must not be opened"
        assert link._worker is current and link.alive
        assert link.replacements == MAX_BLOCKED_WORKERS
        assert len(set(wedged)) == MAX_BLOCKED_WORKERS + 1
        assert not link.connected and not board.enabled() and board.setpoint_counts() == [0] * 6
        # When the requests return, the replaced workers end and the current one carries on.
        wedge.clear()
        release.set()
        wait_until(lambda: link.blocked_workers == 0, what="the replaced workers ended")
        wait_until(lambda: link.connected, what="the current worker reconnected")
        assert link.submit(np.array([20.0] * 6), True, link.fault_generation)
        wait_until(lambda: board.enabled() and board.setpoint_counts() == [2000] * 6)
    finally:
        release.set()
        assert link.stop_and_vent()


class _WedgesOnSetpoints(ModbusValves):
    """A setpoint write that waits while ``block`` is set; records every coil write after."""

    def __init__(self, config: LinkConfig) -> None:
        super().__init__(config, MAP)
        self.block = threading.Event()
        self.release = threading.Event()
        self.coil_writes: list[bool] | None = None

    def write_setpoints(self, counts: list[int]) -> None:
        if self.block.is_set():
            self.block.clear()
            self.release.wait(30)
        super().write_setpoints(counts)

    def write_enable(self, enabled: bool) -> None:
        if self.coil_writes is not None:
            self.coil_writes.append(enabled)
        super().write_enable(enabled)


def test_a_cycle_under_way_when_a_fault_comes_never_sets_the_coil_again(
    board: ValveBoard,
) -> None:
    config = LinkConfig(port=board.port, io_timeout_s=0.05, period_s=0.02)
    valves = _WedgesOnSetpoints(config)
    link = ValveLink(valves, limit_kpa=250.0).start()
    try:
        wait_until(lambda: link.connected)
        assert link.submit(np.array([30.0] * 6), True, 0)
        wait_until(board.enabled)
        valves.block.set()
        assert link.submit(np.array([40.0] * 6), True, 0)  # this cycle wedges
        wait_until(lambda: link.last_cycle_age_s() > link.stale_after_s, what="stale")
        link.declare_fault("stuck")
        assert link.emergency_vent() and not board.enabled()
        valves.coil_writes = []
        valves.release.set()  # the wedged cycle resumes after the vent
        wait_until(lambda: link.connected, what="reconnected after the void cycle")
        wait_until(lambda: board.setpoint_counts() == [0] * 6, what="vent written")
        assert True not in valves.coil_writes, valves.coil_writes
        assert not board.enabled()
        assert link.readback() is not None and not link.readback().board_enabled
    finally:
        valves.release.set()
        link.stop_and_vent()


def test_a_caller_that_stops_deciding_is_vented_by_the_link(board: ValveBoard) -> None:
    config = LinkConfig(port=board.port, io_timeout_s=0.05, period_s=0.02)
    link = ValveLink(ModbusValves(config, MAP), 250.0, watch_caller=True).start()
    try:
        wait_until(lambda: link.connected)
        start = time.monotonic()
        assert link.submit(np.array([30.0] * 6), True, 0)
        wait_until(board.enabled)
        # Nothing is submitted again: the caller's loop has stalled.
        # The vent clears the coil first, then zeroes the setpoints.
        wait_until(
            lambda: not board.enabled() and board.setpoint_counts() == [0] * 6,
            timeout=5.0,
            what="vented by the link",
        )
        assert time.monotonic() - start > link.stale_after_s
        assert link.fault_generation == 1 and link.connected
        assert "no decision from the bridge for" in link.last_error
        assert not link.submit(np.array([30.0] * 6), True, 0)  # decided before the vent
        # A caller that decides again, having seen the fault, drives the valves again.
        assert link.submit(np.array([30.0] * 6), True, 1)
        wait_until(board.enabled)
    finally:
        link.stop_and_vent()


def test_rtu_over_a_null_modem_behaves_as_tcp() -> None:
    """Setpoints scaled and limited, faults, reconnection and vent, over a real serial line."""
    with NullModem() as modem:
        board = ValveBoard(transport="rtu", serial_port=modem.board_port).start()
        config = LinkConfig(
            transport="rtu",
            serial_port=modem.client_port,
            baudrate=115200,
            io_timeout_s=0.2,
            reconnect_backoff_min_s=0.02,
            reconnect_backoff_max_s=0.2,
            period_s=0.02,
        )
        link = ValveLink(ModbusValves(config, MAP), limit_kpa=100.0).start()
        try:
            wait_until(lambda: link.connected, what="connected over rtu")
            board.set_measured_kpa([1.0, 2.0, 3.0, 4.0, 5.0, float("nan")])
            link.submit(np.array([0.0, 12.34, 50.0, 99.99, 100.0, 180.0]), True, 0)
            wait_until(lambda: board.setpoint_counts() == [0, 1234, 5000, 9999, 10000, 10000])
            assert board.enabled()
            wait_until(lambda: link.readback() is not None and link.readback().board_enabled)
            np.testing.assert_allclose(link.readback().measured_kpa[:5], [1, 2, 3, 4, 5])
            board.stop()  # the board goes away; the line stays
            wait_until(lambda: link.fault_generation >= 1, what="fault seen")
            assert "modbus rtu" in link.last_error
            board = ValveBoard(transport="rtu", serial_port=modem.board_port)
            board._setpoints = [1234] * 6  # a board that kept its last state
            board._coil = True
            board.start()
            wait_until(lambda: link.connected, what="reconnected")
            wait_until(lambda: not board.enabled() and board.setpoint_counts() == [0] * 6)
            assert link.submit(np.array([10.0] * 6), True, link.fault_generation)
            wait_until(lambda: board.enabled() and board.setpoint_counts() == [1000] * 6)
        finally:
            assert link.stop_and_vent()
            assert not board.enabled() and board.setpoint_counts() == [0] * 6
            board.stop()
