"""BridgeCore with injected clocks against a live in-process board over real Modbus TCP."""

from __future__ import annotations

import logging
import math
import threading
import time
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from harness import wait_until
from softarm_driver.valves.bridge import BridgeConfig, BridgeCore
from softarm_driver.valves.effector import EffectorConfig
from softarm_driver.valves.link import (
    MAX_BLOCKED_WORKERS,
    LinkConfig,
    ModbusValves,
    Readback,
    ValveLink,
)
from softarm_driver.valves.registers import EffectorOutput, RegisterMap
from softarm_driver.valves.safety import SafetyConfig, SafetyMachine, SafetyOutput, Status
from softarm_sim.valve_board import ValveBoard


class Clock:
    """A clock a test sets."""

    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


class Core:
    """A BridgeCore wired to a board, its clocks and a log the test reads."""

    def __init__(
        self,
        board: ValveBoard,
        *,
        simulated: bool = False,
        safety: SafetyConfig | None = None,
        effector: EffectorConfig | None = None,
        watch_caller: bool = False,
        **bridge: object,
    ) -> None:
        self.steady = Clock(100.0)
        self.node = Clock(1_700_000_000.0)
        self.lines: list[tuple[int, str]] = []
        config = LinkConfig(
            port=board.port, io_timeout_s=0.1, reconnect_backoff_min_s=0.02, period_s=0.02
        )
        safety = safety or SafetyConfig(slew_rate_kpa_per_s=100.0, command_timeout_s=1.0)
        self.link = ValveLink(
            ModbusValves(config, board.register_map),
            safety.max_pressure_kpa,
            effector,
            watch_caller=watch_caller,
        ).start()
        self.core = BridgeCore(
            SafetyMachine(safety),
            self.link,
            BridgeConfig(simulated=simulated, **bridge),
            where="test board",
            node_clock_s=self.node,
            steady_clock_s=self.steady,
            log=lambda level, text: self.lines.append((level, text)),
            start_enabled=True,
            effector=effector,
        )

    def advance(self, seconds: float, node_too: bool = True) -> None:
        self.steady.t += seconds
        if node_too:
            self.node.t += seconds

    def connect(self) -> None:
        wait_until(lambda: self.core.tick().enabled, what="enabled at connection")

    def log(self, level: int = logging.WARNING) -> str:
        return "\n".join(text for lv, text in self.lines if lv >= level)


@pytest.fixture
def board():
    with ValveBoard() as served:
        yield served


def _rig(board: ValveBoard):
    made: list[Core] = []

    def make(**kwargs: object) -> Core:
        made.append(Core(board, **kwargs))
        return made[-1]

    try:
        yield make
    finally:
        for core in made:
            core.core.shutdown()


@pytest.fixture
def rig(board: ValveBoard):
    yield from _rig(board)


def test_a_system_clock_step_neither_skips_the_slew_limit_nor_vents(board, rig) -> None:
    c = rig()
    c.connect()
    assert c.core.command([200.0] * 6, stamp_s=c.node.t)
    c.advance(0.1)
    np.testing.assert_allclose(c.core.tick().setpoint_kpa, [10.0] * 6)  # 100 kPa/s
    c.node.t += 3600.0  # the system clock steps forward an hour; the steady one does not
    c.advance(0.1)
    out = c.core.tick()
    assert out.status is Status.OK
    np.testing.assert_allclose(out.setpoint_kpa, [20.0] * 6)
    assert c.core.command([200.0] * 6, stamp_s=c.node.t)  # publishers share the clock
    c.node.t -= 7200.0  # and back two hours
    c.advance(0.1)
    out = c.core.tick()
    assert out.status is Status.OK and out.enabled
    np.testing.assert_allclose(out.setpoint_kpa, [30.0] * 6)
    wait_until(lambda: board.setpoint_counts() == [3000] * 6, what="written")


def test_stale_and_future_stamps_are_rejected_counted_and_do_not_feed_the_watchdog(
    board, rig
) -> None:
    c = rig(max_command_age_s=0.5)
    c.connect()
    assert c.core.command([20.0] * 6, stamp_s=c.node.t)
    c.advance(0.6)
    assert c.core.tick().status is Status.OK
    assert not c.core.command([90.0] * 6, stamp_s=c.node.t - 0.6)
    assert not c.core.command([90.0] * 6, stamp_s=c.node.t + 5.0)
    assert c.core.safety.rejected["stale_stamp"] == 1
    assert c.core.safety.rejected["future_stamp"] == 1
    assert "2 command(s) rejected for their stamp" in c.core.detail()
    assert "ahead of this node's clock" in c.core.detail()
    wait_until(lambda: board.setpoint_counts() == [2000] * 6, what="last valid command held")
    # A stream of stale commands does not keep the watchdog quiet.
    for _ in range(5):
        c.advance(0.1)
        c.core.command([90.0] * 6, stamp_s=c.node.t - 10.0)
        c.core.tick()
    out = c.core.tick()
    assert out.status is Status.VENTED_WATCHDOG and "rejected for their stamp" in c.core.detail()
    wait_until(lambda: board.setpoint_counts() == [0] * 6 and not board.enabled())
    assert "VENTED_WATCHDOG (vented): watchdog" in c.log()


def test_unstamped_commands_are_counted_or_refused(board, rig) -> None:
    c = rig(accept_unstamped_commands=False)
    c.connect()
    assert not c.core.command([5.0] * 6, stamp_s=0.0)
    assert "unstamped" in c.core.last_stamp_rejection
    lenient = rig()
    lenient.connect()
    assert lenient.core.command([5.0] * 6, stamp_s=0.0) and lenient.core.unstamped == 1


def test_simulated_bridge_waits_for_its_clock(board, rig) -> None:
    c = rig(simulated=True)
    c.node.t = 0.0
    time.sleep(0.2)
    assert not c.core.tick().enabled
    assert not c.core.command([5.0] * 6, stamp_s=0.0)
    assert c.core.safety.rejected["clock_not_started"] == 1
    assert c.core.enable() == (
        False,
        "not enabled: use_sim_time is set and /clock has not started",
    )
    assert "waiting for /clock" in c.core.detail()
    c.node.t = 50.0
    c.connect()
    assert c.core.command([5.0] * 6, stamp_s=50.0)


def test_overpressure_on_the_board_is_a_latched_device_fault(board, rig) -> None:
    c = rig(safety=SafetyConfig(slew_rate_kpa_per_s=1e6, command_timeout_s=60.0))
    c.connect()
    c.core.command([100.0] * 6, stamp_s=c.node.t)
    c.advance(0.1)
    c.core.tick()
    wait_until(lambda: board.setpoint_counts() == [10000] * 6)
    board.set_measured_kpa([600.0] * 6)
    wait_until(lambda: c.core.tick().status is Status.DEVICE_ERROR, what="overpressure seen")
    assert "board reports overpressure: s1_a=600.0 kPa" in c.core.output.detail
    wait_until(lambda: not board.enabled() and board.setpoint_counts() == [0] * 6)
    assert "DEVICE_ERROR (vented): test board: board reports overpressure" in c.log(logging.ERROR)
    # Re-enabled while the sensors still read 600 kPa: the fault comes straight back.
    assert c.core.enable()[0]
    wait_until(lambda: c.core.tick().status is Status.DEVICE_ERROR, what="fault again")


def test_sensors_far_from_the_setpoint_for_longer_than_the_valves_need_is_a_fault(
    board, rig
) -> None:
    c = rig(
        safety=SafetyConfig(slew_rate_kpa_per_s=1e6, command_timeout_s=60.0),
        pressure_tolerance_kpa=10.0,
        pressure_settle_s=0.3,
    )
    board.set_measured_kpa([0.0] * 6)
    c.connect()
    c.core.command([100.0, 0, 0, 0, 0, 0], stamp_s=c.node.t)
    c.advance(0.1)
    start = time.monotonic()
    c.core.tick()
    board.set_measured_kpa([95.0, 0, 0, 0, 0, 0])  # within tolerance: fine for any time
    time.sleep(0.5)
    assert c.core.tick().status is Status.OK
    board.set_measured_kpa([20.0, 0, 0, 0, 0, 0])  # a leak: the chamber does not follow
    wait_until(lambda: c.core.tick().status is Status.DEVICE_ERROR, what="disagreement")
    assert time.monotonic() - start > 0.8
    assert "sensors disagree with its setpoints: measured s1_a=20.0 kPa" in c.core.output.detail
    assert "against s1_a=100.0 kPa written" in c.core.output.detail


def test_a_slow_board_does_not_switch_the_pressure_checks_off(board, rig) -> None:
    """A reading older than a few periods, from a link that is not stuck, is still judged."""
    c = rig(safety=SafetyConfig(slew_rate_kpa_per_s=1e6, command_timeout_s=60.0))
    c.connect()
    period = c.link.period_s
    assert 6 * period < c.link.stale_after_s  # slow, but within what a cycle may take
    real = c.link.readback

    def slow_reading() -> Readback:
        reading = real()
        measured = np.full(6, 600.0)
        return replace(reading, measured_kpa=measured, monotonic_s=time.monotonic() - 6 * period)

    c.link.readback = slow_reading
    out = c.core.tick()
    assert out.status is Status.DEVICE_ERROR, out.detail
    assert "board reports overpressure: s1_a=600.0 kPa" in out.detail


def test_a_bridge_that_stops_deciding_is_vented_by_its_link_and_says_why(board, rig) -> None:
    c = rig(
        safety=SafetyConfig(slew_rate_kpa_per_s=1e6, command_timeout_s=60.0), watch_caller=True
    )
    c.connect()
    c.core.command([80.0] * 6, stamp_s=c.node.t)
    c.advance(0.1)
    c.core.tick()
    wait_until(lambda: board.setpoint_counts() == [8000] * 6 and board.enabled())
    # No tick for longer than the link allows (an executor stalled): the link vents alone.
    # The vent clears the coil first, then zeroes the setpoints.
    wait_until(
        lambda: not board.enabled() and board.setpoint_counts() == [0] * 6,
        timeout=5.0,
        what="vented by the link",
    )
    out = c.core.tick()
    assert out.status is Status.DEVICE_ERROR and "no decision from the bridge" in out.detail
    assert "DEVICE_ERROR (vented): modbus tcp" in c.log(logging.ERROR)
    assert not board.enabled()


class _Dies(ModbusValves):
    def read_measured(self) -> list[int]:
        if getattr(self, "die", False):
            self.die = False
            raise SystemExit  # ends a thread silently, past any `except Exception`
        return super().read_measured()


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_dead_link_thread_is_a_device_fault_vented_and_restarted(board, rig) -> None:
    c = rig(safety=SafetyConfig(slew_rate_kpa_per_s=1e6, command_timeout_s=60.0))
    c.link.stop_and_vent()
    valves = _Dies(c.link._config, board.register_map)
    c.link = c.core.link = ValveLink(valves, 250.0).start()
    c.connect()
    c.core.command([80.0] * 6, stamp_s=c.node.t)
    c.advance(0.1)
    c.core.tick()
    wait_until(lambda: board.setpoint_counts() == [8000] * 6 and board.enabled())
    valves.die = True
    wait_until(lambda: not c.link.alive, what="thread ended")
    out = c.core.tick()
    assert out.status is Status.DEVICE_ERROR and "link thread ended unexpectedly" in out.detail
    assert not board.enabled() and board.setpoint_counts() == [0] * 6  # vented at once
    assert "emergency vent of test board confirmed" in c.log()
    assert c.link.alive and c.link.restarts == 1
    drive_again(c, board)


def drive_again(c, board: ValveBoard) -> None:
    """After a fault: the link connects again, and enabled, a new command reaches the board."""
    wait_until(lambda: c.link.connected, what="the link connected again")
    assert c.core.enable()[0]
    c.core.command([10.0] * 6, stamp_s=c.node.t)
    c.advance(0.1)
    c.core.tick()
    wait_until(lambda: board.setpoint_counts() == [1000] * 6 and board.enabled())


class _Wedge:
    """Once armed, the next measured-pressure read on any connection waits for ``release``.

    A wedged driver, as no request timeout covers; ``wedged`` counts the requests caught.
    """

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.armed = threading.Event()
        self.released = threading.Event()
        self.wedged = 0
        read_measured = ModbusValves.read_measured

        def wedges(valves: ModbusValves) -> list[int]:
            if self.armed.is_set():
                self.armed.clear()
                self.wedged += 1
                self.released.wait(30)
            return read_measured(valves)

        monkeypatch.setattr(ModbusValves, "read_measured", wedges)

    def catch_one(self) -> None:
        """Wedge the link's next cycle and wait until it is caught."""
        wedged = self.wedged
        self.armed.set()
        wait_until(lambda: self.wedged > wedged, what="the link's request wedged")

    def release(self) -> None:
        self.armed.clear()
        self.released.set()


def stuck_rig(rig, board: ValveBoard) -> Core:
    """A connected core whose link has a short stale bound."""
    c = rig(safety=SafetyConfig(slew_rate_kpa_per_s=1e6, command_timeout_s=60.0))
    c.link.stop_and_vent()
    config = replace(c.link._config, io_timeout_s=0.05)
    c.link = c.core.link = ValveLink(ModbusValves(config, board.register_map), 250.0).start()
    c.connect()
    return c


def tick_until_stuck(c: Core) -> SafetyOutput:
    """Tick (without moving the bridge's clocks) until the bridge sees the link stuck again."""

    def seen() -> int:
        return sum("DEVICE_ERROR: test board: link stuck" in text for _, text in c.lines)

    before = seen()

    def ticked_and_seen() -> bool:
        c.core.tick()
        return seen() > before

    wait_until(ticked_and_seen, what="stuck link seen")
    return c.core.output


def test_a_stuck_link_worker_is_vented_replaced_and_counted(board, rig, monkeypatch) -> None:
    wedge = _Wedge(monkeypatch)
    c = stuck_rig(rig, board)
    try:
        c.core.command([80.0] * 6, stamp_s=c.node.t)
        c.advance(0.1)
        c.core.tick()
        wait_until(lambda: board.setpoint_counts() == [8000] * 6 and board.enabled())
        stuck = c.link._worker.thread
        wedge.catch_one()
        out = tick_until_stuck(c)
        assert out.status is Status.DEVICE_ERROR and not out.enabled
        assert "replaced by a new worker on a new connection" in out.detail
        assert "DEVICE_ERROR: test board: link stuck" in c.log(logging.ERROR)
        assert "emergency vent of test board confirmed" in c.log()
        assert not board.enabled() and board.setpoint_counts() == [0] * 6
        counters = c.core.counters()
        assert counters["link_replacements"] == 1 and counters["link_blocked_workers"] == 1
        assert counters["link_alive"] and counters["link_restarts"] == 0
        assert stuck.is_alive() and c.link._worker.thread is not stuck
        # The bridge drives the valves again through the new worker, once enabled.
        drive_again(c, board)
        wedge.release()
        wait_until(lambda: not stuck.is_alive(), what="the stuck thread ended")
        assert c.core.counters()["link_blocked_workers"] == 0
        assert c.core.tick().status is Status.OK
        assert board.setpoint_counts() == [1000] * 6 and board.enabled()
    finally:
        wedge.release()


def test_past_the_bound_a_stuck_worker_is_not_replaced_and_the_bridge_says_so(
    board, rig, monkeypatch
) -> None:
    wedge = _Wedge(monkeypatch)
    c = stuck_rig(rig, board)
    try:
        for n in range(1, MAX_BLOCKED_WORKERS + 1):
            wait_until(lambda: c.link.connected, what=f"worker {n} connected")
            wedge.catch_one()
            assert "replaced by a new worker" in tick_until_stuck(c).detail
            assert c.core.counters()["link_replacements"] == n
        wait_until(lambda: c.link.connected, what="the last worker connected")
        wedge.catch_one()
        out = tick_until_stuck(c)
        assert out.status is Status.DEVICE_ERROR and not out.enabled
        assert (
            f"not replaced: {MAX_BLOCKED_WORKERS} workers replaced before are still blocked "
            f"(at most {MAX_BLOCKED_WORKERS}), so the valves stay vented" in out.detail
        )
        assert "link stuck: no complete write/read cycle for" in c.log(logging.ERROR)
        assert out.detail in c.log(logging.ERROR)  # the DEVICE_ERROR line says why
        counters = c.core.counters()
        assert counters["link_replacements"] == MAX_BLOCKED_WORKERS
        assert counters["link_blocked_workers"] == MAX_BLOCKED_WORKERS
        assert not board.enabled() and board.setpoint_counts() == [0] * 6
        ok, why = c.core.enable()
        assert not ok and "not connected" in why
        # Once the requests return, the replaced workers end and the link recovers.
        wedge.release()
        wait_until(lambda: c.core.counters()["link_blocked_workers"] == 0)
        wait_until(lambda: c.link.connected, what="reconnected")
        assert c.core.enable()[0]
    finally:
        wedge.release()


# ----- the end effector on the board's digital output

COIL = EffectorOutput("coil", 3)
REGISTER = EffectorOutput("register", 40, on_value=0x5A5A)


@pytest.fixture(params=[COIL, REGISTER], ids=["coil", "register"])
def gripper_board(request):
    with ValveBoard(effector=request.param) as served:
        yield served


@pytest.fixture
def grip_rig(gripper_board: ValveBoard):
    yield from _rig(gripper_board)


def gripper(rig, board: ValveBoard, rule: str = "release") -> Core:
    """A connected core whose suction cup sits on the board's effector output."""
    c = rig(effector=EffectorConfig("suction", rule, board.effector))
    c.connect()
    return c


def test_a_grip_reaches_the_output_and_is_read_back(gripper_board, grip_rig) -> None:
    c = gripper(grip_rig, gripper_board)
    assert c.core.grip(True) == (True, "suction on: gripping on request")
    wait_until(gripper_board.effector_on, what="effector output on")
    raw = gripper_board.effector.encode(True)
    assert gripper_board.effector_raw() == raw  # the coil set, or the register's on value
    wait_until(lambda: c.core.effector_status().output_on is True, what="read back on")
    status = c.core.effector_status()
    assert status.commanded_on and status.kind == "suction" and status.fault_rule == "release"
    assert gripper_board.enabled()  # the valves' enable coil is untouched by the grip
    assert c.core.grip(False)[0]
    wait_until(lambda: not gripper_board.effector_on(), what="effector output off")
    wait_until(lambda: c.core.effector_status().output_on is False, what="read back off")
    info = c.log(logging.INFO)
    assert "effector suction on: gripping on request" in info
    assert "effector suction off: released on request" in info


def test_a_grip_is_refused_while_vented_or_without_an_effector(gripper_board, grip_rig) -> None:
    c = gripper(grip_rig, gripper_board)
    c.core.vent()
    ok, why = c.core.grip(True)
    assert not ok and "valves vented" in why
    assert c.core.grip(False)[0]  # letting go is always allowed
    bare = grip_rig()
    bare.connect()
    ok, why = bare.core.grip(True)
    assert not ok and "effector_kind none" in why
    assert c.core.effector.refused == 1 and bare.core.effector.refused == 1
    time.sleep(0.1)
    assert not gripper_board.effector_on()


@pytest.mark.parametrize(
    ("rule", "vent"),
    [
        ("release", "watchdog"),
        ("release", "vent"),
        ("release", "shutdown"),
        ("hold", "watchdog"),
        ("hold", "vent"),
        ("hold", "shutdown"),
    ],
)
def test_the_fault_rule_decides_the_grip_on_every_vent(rule: str, vent: str) -> None:
    with ValveBoard(effector=COIL) as board, contextmanager(_rig)(board) as rig:
        fault_rule_case(gripper(rig, board, rule), board, rule, vent)


def fault_rule_case(c: Core, board: ValveBoard, rule: str, vent: str) -> None:
    """Grip, vent by ``vent``, and check that ``rule`` was applied on the board."""
    assert c.core.command([50.0] * 6, stamp_s=c.node.t)
    assert c.core.grip(True)[0]
    wait_until(board.effector_on, what="gripping")
    if vent == "watchdog":
        c.advance(1.5)  # command_timeout_s is 1 s
        assert c.core.tick().status is Status.VENTED_WATCHDOG
    elif vent == "vent":
        c.core.vent()
    else:
        assert c.core.shutdown()
    wait_until(lambda: not board.enabled(), what="vented")
    if rule == "release":
        wait_until(lambda: not board.effector_on(), what="released by the vent")
        assert not c.core.effector.commanded_on
        assert "released by a vent (effector_on_fault release)" in c.log()
    else:
        time.sleep(0.2)  # several link cycles: the output must stay on
        assert board.effector_on() and c.core.effector.commanded_on
        assert "still gripping through a vent (effector_on_fault hold)" in c.log()
    assert not board.enabled() and board.setpoint_counts() == [0] * 6


def test_an_output_that_does_not_read_back_is_a_device_fault(gripper_board, grip_rig) -> None:
    c = gripper(grip_rig, gripper_board)
    assert c.core.grip(True)[0]
    wait_until(gripper_board.effector_on, what="gripping")
    gripper_board.force_effector(0)  # the output stage drops it: written on, reads off
    wait_until(lambda: c.core.tick().status is Status.DEVICE_ERROR, what="mismatch seen")
    assert "effector output mismatch: wrote on" in c.core.output.detail
    assert "DEVICE_ERROR (vented): test board: effector output mismatch" in c.log(logging.ERROR)
    # The device fault vented the valves, and the release rule let go (logged at ERROR).
    assert not c.core.effector.commanded_on
    assert "released by a vent" in c.log(logging.ERROR)
    wait_until(lambda: not gripper_board.enabled(), what="vented")


# ----- the property: whatever arrives, the board never sees more than the limit


garbage = st.one_of(
    st.lists(st.floats(-1e6, 1e6), min_size=6, max_size=6),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=6, max_size=6),
    st.lists(st.floats(-1e3, 1e3), min_size=0, max_size=9),
    st.lists(
        st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 250.0, 250.01, 1e308, 655.35]),
        min_size=6,
        max_size=6,
    ),
)
#: Examples times the shortest stream: at least 10,000 command values through the link.
EXAMPLES, STREAM_MIN = 225, 45
stream = st.lists(
    st.tuples(garbage, st.floats(0.0, 0.05), st.sampled_from(["softarm_base", "", "world"])),
    min_size=STREAM_MIN,
    max_size=70,
)


@pytest.fixture(scope="module")
def shared_board():
    with ValveBoard() as served:
        yield served


@settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[
        HealthCheck.function_scoped_fixture,
        HealthCheck.too_slow,
        HealthCheck.large_base_example,
    ],
)
@given(
    commands=stream,
    limit=st.floats(0.0, 250.0),
    # The board's full scale (kPa, counts per kPa), and the bridge's counts_per_kpa off the
    # board's own ratio by up to one count at full scale.
    scale=st.tuples(st.floats(150.0, 600.0), st.floats(20.0, 100.0), st.floats(-0.99, 0.99)),
)
def test_no_stream_through_the_real_link_puts_more_than_the_limit_on_the_board(
    shared_board: ValveBoard, commands: list, limit: float, scale: tuple[float, float, float]
) -> None:
    full_scale_kpa, counts_per_kpa, skew = scale
    full_scale_counts = min(65535, round(full_scale_kpa * counts_per_kpa))
    board_scale = full_scale_counts / full_scale_kpa
    ours = board_scale + skew / full_scale_kpa
    mapping = RegisterMap(
        counts_per_kpa=ours, full_scale_counts=full_scale_counts, full_scale_kpa=full_scale_kpa
    )
    board = shared_board
    board.register_map = mapping  # the board reads its writes on its own full scale
    config = LinkConfig(port=board.port, io_timeout_s=0.5, period_s=0.005)
    safety = SafetyMachine(SafetyConfig(max_pressure_kpa=limit, slew_rate_kpa_per_s=2000.0))
    link = ValveLink(ModbusValves(config, mapping), limit).start()
    before = len(board.write_history())
    try:
        wait_until(lambda: link.connected, 10, "connected")
        now = 0.0
        safety.enable(now)
        for k, (values, dt, frame) in enumerate(commands):
            now += dt
            safety.command(values, now, frame)
            out = safety.step(now)
            assert link.submit(out.setpoint_kpa, out.enabled, link.fault_generation)
            if k % 15 == 0:
                writes = board.write_count
                wait_until(lambda w=writes: board.write_count > w, 10, "a write")
    finally:
        link.stop_and_vent()
    written = board.write_history()[before:]
    assert written, "the link wrote nothing"
    for counts in written:
        assert max(counts) <= mapping.limit_counts(limit)
        assert float(np.max(mapping.board_kpa(counts))) <= limit + 1e-9, (counts, limit)
    assert written[-1] == (0,) * 6
