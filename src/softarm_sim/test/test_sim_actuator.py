"""The actuator model: valve lag, saturation, creep and rate-dependent hysteresis."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from softarm_sim import ActuatorBank, SimulatorConfig, staircase_response

CONFIG = SimulatorConfig.default()
INTERVALS_S = (0.3, 1.0, 3.0, 10.0)


def test_loading_and_unloading_differ_on_a_staircase() -> None:
    response = staircase_response(CONFIG, 10.0)
    gap = response.unloading_m - response.loading_m
    inner = slice(1, -1)
    # Loading needs more pressure for the same length: unloading is longer at every level.
    assert np.all(gap[inner] > 0.5e-3), gap
    assert response.loop_width_m > 2e-3
    # The loop closes at the top and (after slow steps) at zero.
    assert gap[-1] == 0.0 and abs(gap[0]) < 0.2e-3


def test_faster_steps_give_a_wider_loop() -> None:
    widths = [staircase_response(CONFIG, interval).loop_width_m for interval in INTERVALS_S]
    assert all(a > b for a, b in itertools.pairwise(widths)), widths
    assert widths[0] > 1.3 * widths[-1], widths


def test_without_creep_the_loop_does_not_depend_on_the_interval() -> None:
    # With creep off and a fast valve only the rate-independent play remains.
    config = CONFIG.replace(creep_fraction=0.0, valve_tau_inflate_s=0.01, valve_tau_deflate_s=0.01)
    widths = [staircase_response(config, interval).loop_width_m for interval in (0.3, 10.0)]
    assert widths[0] == pytest.approx(widths[1], rel=1e-6)


def test_the_valve_is_a_first_order_lag() -> None:
    bank = ActuatorBank(CONFIG, np.ones(6))
    bank.step(np.full((1, 6), 100.0), CONFIG.valve_tau_inflate_s)
    np.testing.assert_allclose(bank.pressure_kpa, 100.0 * (1 - math.exp(-1)), rtol=1e-12)
    bank.step(np.zeros((1, 6)), 5.0)
    bank.step(np.full((1, 6), 200.0), 10.0)
    bank.step(np.zeros((1, 6)), CONFIG.valve_tau_deflate_s)
    np.testing.assert_allclose(bank.pressure_kpa, 200.0 * math.exp(-1), rtol=1e-6)


def test_elongation_saturates_and_creeps() -> None:
    bank = ActuatorBank(CONFIG, np.ones(6))
    levels = (50.0, 100.0, 200.0, 250.0)
    settled = []
    for level in levels:
        bank.step(np.full((1, 6), level), 60.0)
        settled.append(bank.elongation_m[0, 0])
    # Saturation: 50 kPa more at the top adds far less than 50 kPa in the middle.
    assert settled[3] - settled[2] < 0.5 * (settled[1] - settled[0])
    assert settled[3] < CONFIG.extension_max_m
    # Creep: after a step the elongation keeps growing for seconds.
    bank = ActuatorBank(CONFIG, np.ones(6))
    bank.step(np.full((1, 6), 150.0), 1.0)
    early = bank.elongation_m[0, 0]
    bank.step(np.full((1, 6), 150.0), 9.0)
    late = bank.elongation_m[0, 0]
    assert late - early > 0.2 * CONFIG.creep_fraction * late


def test_one_long_step_equals_many_short_ones() -> None:
    rng = np.random.default_rng(0)
    one, many = ActuatorBank(CONFIG, np.ones(6)), ActuatorBank(CONFIG, np.ones(6))
    for _ in range(20):
        command = rng.uniform(0, 250, (1, 6))
        one.step(command, 3.0)
        for _ in range(6):
            many.step(command, 0.5)
    np.testing.assert_allclose(one.elongation_m, many.elongation_m, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(one.pressure_kpa, many.pressure_kpa, rtol=1e-9)
