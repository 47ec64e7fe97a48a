"""The valve safety state machine: limits, rejection, slew, watchdog, vents, faults."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm_common.channels import PRESSURE_CEILING_KPA
from softarm_common.errors import ConfigError
from softarm_driver.valves.registers import RegisterMap
from softarm_driver.valves.safety import SafetyConfig, SafetyMachine, Status

FAST = SafetyConfig(slew_rate_kpa_per_s=1e6, command_timeout_s=1.0)


def enabled_machine(config: SafetyConfig = FAST, now: float = 0.0) -> SafetyMachine:
    machine = SafetyMachine(config)
    machine.enable(now)
    machine.step(now)
    return machine


def test_starts_vented_and_disabled_until_a_person_enables() -> None:
    machine = SafetyMachine(FAST)
    assert machine.command([10.0] * 6, now_s=0.0)  # valid, but not applied while disabled
    out = machine.step(0.1)
    assert out.status is Status.VENTED_COMMAND and not out.enabled
    np.testing.assert_array_equal(out.setpoint_kpa, np.zeros(6))
    machine.enable(0.2)
    out = machine.step(0.3)
    # Enabling does not apply the command from before it.
    assert out.status is Status.OK and out.enabled and "waiting" in out.detail
    np.testing.assert_array_equal(out.setpoint_kpa, np.zeros(6))
    assert machine.command([10.0] * 6, now_s=0.4)
    np.testing.assert_allclose(machine.step(0.5).setpoint_kpa, [10.0] * 6)


def test_every_setpoint_is_clipped_into_zero_to_max() -> None:
    machine = enabled_machine(SafetyConfig(max_pressure_kpa=120.0, slew_rate_kpa_per_s=1e6))
    assert machine.command([-50.0, 0.0, 60.0, 120.0, 121.0, 1e9], now_s=0.0, frame_id="")
    out = machine.step(1.0)
    np.testing.assert_allclose(out.setpoint_kpa, [0.0, 0.0, 60.0, 120.0, 120.0, 120.0])
    assert machine.clipped == 1 and machine.accepted == 1


@pytest.mark.parametrize("limit", [-1.0, 250.001, 1000.0, math.nan])
def test_the_limit_itself_can_never_exceed_the_ceiling(limit: float) -> None:
    with pytest.raises(ConfigError, match="max_pressure_kpa"):
        SafetyConfig(max_pressure_kpa=limit)


@pytest.mark.parametrize(
    ("values", "frame", "reason"),
    [
        ([1, 2, math.nan, 4, 5, 6], "softarm_base", "non_finite"),
        ([1, 2, 3, 4, 5, math.inf], "softarm_base", "non_finite"),
        ([1, 2, 3, 4, 5, -math.inf], "", "non_finite"),
        ([1, 2, 3], "softarm_base", "wrong_length"),
        ([1] * 7, "softarm_base", "wrong_length"),
        ([[1, 2], [3]], "", "wrong_length"),
        (["a"] * 6, "", "not_numbers"),
        ([1] * 6, "world", "unknown_frame"),
    ],
)
def test_bad_commands_are_rejected_counted_and_the_last_valid_one_stays(
    values: list, frame: str, reason: str
) -> None:
    machine = enabled_machine()
    assert machine.command([20.0] * 6, now_s=0.0, frame_id="softarm_base")
    assert machine.step(0.1).setpoint_kpa.tolist() == [20.0] * 6
    assert not machine.command(values, now_s=0.2, frame_id=frame)
    assert machine.rejected[reason] == 1 and sum(machine.rejected.values()) == 1
    assert machine.last_rejection.startswith(reason)
    out = machine.step(0.3)
    assert out.status is Status.OK
    assert out.setpoint_kpa.tolist() == [20.0] * 6
    # A rejected command does not feed the watchdog: it trips from the last valid one.
    assert machine.step(1.05).status is Status.VENTED_WATCHDOG


def test_slew_rate_limits_rise_and_fall_but_venting_is_immediate() -> None:
    machine = enabled_machine(SafetyConfig(slew_rate_kpa_per_s=100.0, command_timeout_s=60.0))
    machine.command([200.0, 0, 0, 0, 0, 50.0], now_s=0.0)
    assert machine.step(0.5).setpoint_kpa[0] == pytest.approx(50.0)
    assert machine.step(1.0).setpoint_kpa[0] == pytest.approx(100.0)
    out = machine.step(1.0)
    assert out.setpoint_kpa[0] == pytest.approx(100.0)  # no time, no change
    assert out.setpoint_kpa[5] == pytest.approx(50.0)  # reached, held
    machine.command([0.0] * 6, now_s=1.0)
    assert machine.step(1.25).setpoint_kpa[0] == pytest.approx(75.0)
    machine.vent()
    out = machine.step(1.26)
    assert out.status is Status.VENTED_COMMAND
    np.testing.assert_array_equal(out.setpoint_kpa, np.zeros(6))


def test_watchdog_vents_on_time_and_needs_reenable_and_a_new_command() -> None:
    machine = enabled_machine(SafetyConfig(command_timeout_s=2.0, slew_rate_kpa_per_s=1e6))
    machine.command([30.0] * 6, now_s=10.0)
    assert machine.step(11.999).status is Status.OK
    assert machine.step(12.0).setpoint_kpa.tolist() == [30.0] * 6
    out = machine.step(12.001)
    assert out.status is Status.VENTED_WATCHDOG and not out.enabled
    assert "command_timeout_s=2.0" in out.detail
    np.testing.assert_array_equal(out.setpoint_kpa, np.zeros(6))
    # A fresh command alone does not resume; re-enabling alone neither.
    machine.command([30.0] * 6, now_s=12.5)
    assert machine.step(12.6).status is Status.VENTED_WATCHDOG
    machine.enable(13.0)
    out = machine.step(13.1)
    assert out.status is Status.OK and out.setpoint_kpa.tolist() == [0.0] * 6
    machine.command([40.0] * 6, now_s=13.2)
    assert machine.step(13.3).setpoint_kpa.tolist() == [40.0] * 6
    assert machine.vents["VENTED_WATCHDOG"] == 1


def test_no_watchdog_before_the_first_command_after_enable() -> None:
    machine = enabled_machine(SafetyConfig(command_timeout_s=1.0))
    assert machine.step(100.0).status is Status.OK


def test_a_vent_request_latches_until_enable_a_command_never_overrides_it() -> None:
    machine = enabled_machine()
    machine.command([10.0] * 6, now_s=0.0)
    machine.vent()
    assert machine.step(0.1).status is Status.VENTED_COMMAND
    assert machine.command([11.0] * 6, now_s=0.2)  # valid and counted, not applied
    out = machine.step(0.3)
    assert out.status is Status.VENTED_COMMAND and not out.enabled
    assert out.setpoint_kpa.tolist() == [0.0] * 6 and "call enable" in out.detail
    machine.enable(0.4)
    assert machine.step(0.5).setpoint_kpa.tolist() == [0.0] * 6  # enable applies nothing old
    machine.command([12.0] * 6, now_s=0.6)
    assert machine.step(0.7).setpoint_kpa.tolist() == [12.0] * 6
    machine.disable()
    machine.command([12.0] * 6, now_s=0.8)
    out = machine.step(0.9)
    assert out.status is Status.VENTED_COMMAND and not out.enabled
    assert out.setpoint_kpa.tolist() == [0.0] * 6


def test_with_a_simulated_arm_clock_the_slew_limit_runs_in_arm_time() -> None:
    """A simulated arm's valves move in its time: at 10x, ten times the steady-clock slew."""
    machine = SafetyMachine(SafetyConfig(slew_rate_kpa_per_s=100.0, command_timeout_s=1000.0))
    machine.enable(0.0)
    machine.step(0.0, arm_s=50.0)
    machine.command([200.0] * 6, now_s=0.0, arm_s=50.0)
    out = machine.step(0.1, arm_s=51.0)  # 0.1 s of steady time, 1 s of arm time
    assert out.status is Status.OK
    np.testing.assert_allclose(out.setpoint_kpa, [100.0] * 6)
    # A held arm clock holds the valves, whatever the steady clock does.
    np.testing.assert_allclose(machine.step(0.5, arm_s=51.0).setpoint_kpa, [100.0] * 6)
    # Without a second clock (a real arm) only the steady clock counts.
    steady_only = SafetyMachine(SafetyConfig(slew_rate_kpa_per_s=100.0, command_timeout_s=1000.0))
    steady_only.enable(0.0)
    steady_only.step(0.0)
    steady_only.command([200.0] * 6, now_s=0.0)
    np.testing.assert_allclose(steady_only.step(0.1).setpoint_kpa, [10.0] * 6)


def test_with_two_clocks_the_watchdog_trips_when_either_says_so() -> None:
    config = SafetyConfig(slew_rate_kpa_per_s=1e6, command_timeout_s=1.0)
    arm_held = enabled_machine(config)
    arm_held.command([30.0] * 6, now_s=0.0, arm_s=10.0)
    assert arm_held.step(0.9, arm_s=10.0).status is Status.OK
    out = arm_held.step(1.01, arm_s=10.0)  # wall time passed, arm time held
    assert out.status is Status.VENTED_WATCHDOG and "no valid command for 1.010 s" in out.detail
    lock_step = enabled_machine(config)
    lock_step.command([30.0] * 6, now_s=0.0, arm_s=10.0)
    out = lock_step.step(0.05, arm_s=11.5)  # arm time ran ahead of the wall
    assert out.status is Status.VENTED_WATCHDOG and "of arm time" in out.detail
    back = enabled_machine(config)
    back.command([30.0] * 6, now_s=0.0, arm_s=10.0)
    back.step(0.01, arm_s=10.0)
    assert "arm clock went back" in back.step(0.02, arm_s=9.0).detail


def test_callers_rejections_are_counted_by_reason() -> None:
    machine = enabled_machine()
    assert not machine.reject("stale_stamp", "stamp 5 s old")
    assert machine.rejected["stale_stamp"] == 1 and machine.last_rejection.startswith("stale")
    assert machine.counters()["rejected_stale_stamp"] == 1
    with pytest.raises(ValueError, match="unknown rejection reason"):
        machine.reject("because", "no")


@pytest.mark.parametrize("status", [Status.DEVICE_ERROR, Status.ESTOP])
def test_faults_and_estop_vent_until_reenabled(status: Status) -> None:
    machine = enabled_machine()
    machine.command([10.0] * 6, now_s=0.0)
    if status is Status.ESTOP:
        machine.estop("board dropped its enable coil")
    else:
        machine.device_fault("timeout reading input registers")
    machine.vent()  # a weaker vent does not hide the fault
    machine.command([10.0] * 6, now_s=0.1)
    out = machine.step(0.2)
    assert out.status is status and not out.enabled
    assert out.setpoint_kpa.tolist() == [0.0] * 6
    machine.enable(0.3)
    machine.command([5.0] * 6, now_s=0.4)
    assert machine.step(0.5).setpoint_kpa.tolist() == [5.0] * 6


def test_enabling_at_a_later_instant_than_the_next_step_is_not_a_clock_jump() -> None:
    machine = SafetyMachine(FAST)
    machine.step(10.0)
    machine.enable(10.5)  # the caller read its clock after deciding the step's time
    out = machine.step(10.2)
    assert out.status is Status.OK and out.enabled and "enabled at 10.500 s" in out.detail


def test_a_clock_going_back_vents() -> None:
    machine = enabled_machine(now=5.0)
    machine.command([10.0] * 6, now_s=5.0)
    machine.step(5.1)
    out = machine.step(1.0)
    assert out.status is Status.VENTED_WATCHDOG and "went back" in out.detail


def test_counters_name_every_reason() -> None:
    machine = enabled_machine()
    machine.command([1.0] * 5, now_s=0.0)
    counters = machine.counters()
    assert counters["rejected_wrong_length"] == 1 and counters["rejected_non_finite"] == 0
    assert {"accepted", "clipped", "vents_vented_watchdog", "vents_device_error"} <= set(counters)


garbage = st.one_of(
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=6, max_size=6),
    st.lists(st.floats(-1e12, 1e12), min_size=0, max_size=9),
    st.lists(
        st.sampled_from([math.nan, math.inf, -math.inf, -1.0, 1e308]), min_size=6, max_size=6
    ),
)
event = st.one_of(
    st.tuples(st.just("command"), garbage, st.sampled_from(["softarm_base", "", "world"])),
    st.tuples(st.just("step"), st.floats(0.0, 0.5), st.none()),
    st.tuples(
        st.sampled_from(["enable", "vent", "disable", "fault", "estop"]), st.none(), st.none()
    ),
)


@settings(max_examples=300, deadline=None)
@given(
    events=st.lists(event, min_size=1, max_size=80),
    limit=st.floats(0.0, PRESSURE_CEILING_KPA),
    slew=st.floats(1.0, 2000.0),
    timeout=st.floats(0.05, 5.0),
)
def test_no_stream_of_commands_and_garbage_exceeds_the_limit_or_the_slew(
    events: list, limit: float, slew: float, timeout: float
) -> None:
    mapping = RegisterMap()
    machine = SafetyMachine(
        SafetyConfig(max_pressure_kpa=limit, slew_rate_kpa_per_s=slew, command_timeout_s=timeout)
    )
    now = 0.0
    previous = np.zeros(6)
    top = mapping.limit_counts(limit)
    for kind, payload, frame in events:
        if kind == "command":
            machine.command(payload, now_s=now, frame_id=frame)
        elif kind == "step":
            now += payload
        elif kind == "enable":
            machine.enable(now)
        elif kind == "vent":
            machine.vent()
        elif kind == "disable":
            machine.disable()
        elif kind == "fault":
            machine.device_fault("injected")
        else:
            machine.estop("injected")
        out = machine.step(now)
        assert np.all(np.isfinite(out.setpoint_kpa))
        assert np.all(out.setpoint_kpa >= 0.0) and np.all(out.setpoint_kpa <= limit)
        counts = mapping.kpa_to_counts(out.setpoint_kpa, limit_kpa=limit)
        assert max(counts) <= top <= 25000
        change = np.abs(out.setpoint_kpa - previous)
        dt = payload if kind == "step" else 0.0
        # Every change is slew-limited, except venting to zero.
        vented = not out.enabled and not out.setpoint_kpa.any()
        assert vented or np.all(change <= slew * dt + 1e-9)
        if out.status is not Status.OK:
            assert not out.setpoint_kpa.any()
        previous = out.setpoint_kpa
