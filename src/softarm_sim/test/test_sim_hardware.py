"""HardwareSim: the fake hardware's clock, lock-step scheduling and valve gate, without ROS."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_driver.valves.safety import SafetyConfig, SafetyMachine, Status
from softarm_sim import SimulatedArm, SimulatorConfig
from softarm_sim.hardware import (
    ClockTick,
    HardwareSim,
    PoseSample,
    ValveSample,
    seconds_to_ns,
)

CONFIG = SimulatorConfig.default()
S = 1_000_000_000


def make(seed: int = 0, max_kpa: float = 250.0, **kwargs: float) -> HardwareSim:
    safety = SafetyMachine(SafetyConfig(max_pressure_kpa=max_kpa), enabled=True)
    return HardwareSim(SimulatedArm(CONFIG, seed=seed), safety=safety, **kwargs)


def of(kind: type, events: list) -> list:
    return [e for e in events if isinstance(e, kind)]


def test_one_lockstep_period_is_sampled_on_its_grid_and_ends_with_the_clock() -> None:
    sim = make()
    assert sim.now_ns == 1 * S
    accepted, events = sim.lockstep([100, 0, 0, 100, 0, 0], 3.0)
    assert accepted and sim.now_ns == 4 * S
    ticks = [e.stamp_ns for e in of(ClockTick, events)]
    assert ticks == [seconds_to_ns(1 + 0.5 * k) for k in range(1, 7)]
    assert [e.stamp_ns for e in of(ValveSample, events)] == ticks
    assert [e.stamp_ns for e in of(PoseSample, events)] == ticks
    assert isinstance(events[-1], ClockTick) and events[-1].stamp_ns == 4 * S
    stamps = [e.stamp_ns for e in events]
    assert stamps == sorted(stamps)
    # The next period continues the grid.
    _, events = sim.lockstep([0] * 6, 3.0)
    assert of(ClockTick, events)[0].stamp_ns == seconds_to_ns(4.5)


def test_rates_that_do_not_divide_the_period_still_end_exactly_on_it() -> None:
    sim = make(state_rate_hz=0.7, pose_rate_hz=10.0, clock_step_s=0.4)
    _, events = sim.lockstep([50] * 6, 3.0)
    states = [e.stamp_ns for e in of(ValveSample, events)]
    assert states == [S + seconds_to_ns(1 / 0.7), S + 2 * seconds_to_ns(1 / 0.7), 4 * S]
    assert len(of(PoseSample, events)) == 30
    assert of(ClockTick, events)[-1].stamp_ns == 4 * S == events[-1].stamp_ns


def test_commands_are_clipped_and_bad_ones_keep_the_last_valid_command() -> None:
    sim = make(max_kpa=200.0)
    sim.lockstep([400, 10, 0, 0, 0, 0], 3.0)
    accepted, events = sim.lockstep([np.nan, 0, 0, 0, 0, 0], 3.0)
    assert not accepted and sim.safety is not None
    assert sim.safety.rejected["non_finite"] == 1
    states = of(ValveSample, events)
    assert len(states) == 6 and sim.now_ns == 7 * S  # a rejected command still covers a period
    for state in states:
        np.testing.assert_array_equal(state.commanded_kpa, [200, 10, 0, 0, 0, 0])
        assert state.status == Status.OK and state.enabled
    assert states[-1].measured_kpa[0] == pytest.approx(200, abs=3)


def test_vent_and_disable_zero_the_valves() -> None:
    sim = make()
    sim.lockstep([150] * 6, 3.0)
    sim.vent()
    vented = sim.valve_sample()
    assert vented.status == Status.VENTED_COMMAND and not vented.commanded_kpa.any()
    assert vented.stamp_ns == 4 * S  # time does not move
    sim.disable("test")
    _, events = sim.lockstep([150] * 6, 3.0)
    last = of(ValveSample, events)[-1]
    assert not last.enabled and not last.commanded_kpa.any()
    assert np.abs(last.measured_kpa).max() < 3  # the chambers emptied
    sim.enable()
    _, events = sim.lockstep([150] * 6, 3.0)
    assert of(ValveSample, events)[-1].commanded_kpa.tolist() == [150.0] * 6


def test_the_watchdog_vents_in_simulated_time_when_free_running() -> None:
    sim = make()
    sim.command([80] * 6)
    events = sim.advance_to(sim.now_ns + 10 * S)
    statuses = [(e.stamp_ns, e.status) for e in of(ValveSample, events)]
    tripped = [t for t, status in statuses if status == Status.VENTED_WATCHDOG]
    # command_timeout_s is 7 s: the first sample after 8 s (1 s start + 7 s) is vented.
    assert tripped and tripped[0] == seconds_to_ns(8.5)
    assert all(status == Status.OK for t, status in statuses if t <= 8 * S)


def test_the_same_seed_gives_the_same_events() -> None:
    commands = np.random.default_rng(0).uniform(0, 250, (10, 6))

    def run(seed: int) -> list:
        sim = make(seed)
        out = []
        for command in commands:
            for event in sim.lockstep(command, 3.0)[1]:
                if isinstance(event, PoseSample):
                    out.append(event.sample.position_m.copy())
                elif isinstance(event, ValveSample):
                    out.append(event.measured_kpa)
        return out

    first, again, other = run(3), run(3), run(4)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not all(np.array_equal(a, b, equal_nan=True) for a, b in zip(first, other, strict=True))


def test_device_setpoints_apply_only_while_the_board_is_enabled() -> None:
    sim = HardwareSim(SimulatedArm(CONFIG.replace(max_pressure_kpa=200.0)))
    sim.set_setpoints([250, 100, 0, 0, 0, 0], enabled=False)
    events = sim.advance_to(sim.now_ns + 2 * S)
    assert not of(ValveSample, events) and of(PoseSample, events)
    assert np.abs(sim.arm.applied_kpa).max() == 0
    sim.set_setpoints([250, 100, 0, 0, 0, 0], enabled=True)
    sim.advance_to(sim.now_ns + 5 * S)
    np.testing.assert_allclose(sim.arm.applied_kpa[0], [200, 100, 0, 0, 0, 0], atol=0.1)
    with pytest.raises(ConfigError, match="device"):
        sim.command([0] * 6)


def test_bad_rates_and_batches_are_refused() -> None:
    with pytest.raises(ConfigError, match="clock_step_s"):
        make(clock_step_s=0.0)
    with pytest.raises(ConfigError, match="one arm"):
        HardwareSim(SimulatedArm(CONFIG, batch=2))
