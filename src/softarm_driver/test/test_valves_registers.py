"""Register scaling: kPa to counts and back, and the limit no conversion can pass."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from softarm_common.channels import PRESSURE_CEILING_KPA
from softarm_common.errors import CommandRejectedError, ConfigError
from softarm_driver.valves.registers import RegisterMap, ScaleError

MAP = RegisterMap()


def test_default_map_is_the_documented_one() -> None:
    assert (MAP.unit_id, MAP.setpoint_address, MAP.measured_address, MAP.enable_coil) == (
        1,
        0,
        0,
        0,
    )
    assert MAP.counts_per_kpa == 100.0
    assert MAP.limit_counts(250.0) == 25000


def test_counts_are_hundredths_of_a_kpa_clipped_to_the_limit() -> None:
    counts = MAP.kpa_to_counts([0.0, 0.004, 12.345, 99.99, 300.0, -5.0], limit_kpa=250.0)
    assert counts == [0, 0, 1234, 9999, 25000, 0]
    assert MAP.kpa_to_counts([math.inf] * 6, limit_kpa=120.0) == [12000] * 6
    assert MAP.kpa_to_counts([-math.inf] * 6, limit_kpa=120.0) == [0] * 6
    # A limit above the ceiling is capped at the ceiling.
    assert MAP.kpa_to_counts([1000.0] * 6, limit_kpa=900.0) == [25000] * 6


def test_nan_and_wrong_length_have_no_count() -> None:
    with pytest.raises(CommandRejectedError, match="NaN"):
        MAP.kpa_to_counts([1, 2, math.nan, 4, 5, 6], limit_kpa=250)
    with pytest.raises(CommandRejectedError, match="6 setpoints"):
        MAP.kpa_to_counts([1, 2, 3], limit_kpa=250)


def test_measured_counts_round_trip_and_no_reading_is_nan() -> None:
    readings = [0.0, 1.25, math.nan, 250.0, 249.99, 3.0]
    counts = MAP.measured_to_counts(readings)
    assert counts[2] == 0xFFFF
    back = MAP.counts_to_kpa(counts)
    assert math.isnan(back[2])
    np.testing.assert_allclose(np.delete(back, 2), np.delete(readings, 2))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"counts_per_kpa": 1000.0, "full_scale_counts": 50000, "full_scale_kpa": 50.0}, "fit"),
        ({"counts_per_kpa": 0.0}, "positive"),
        ({"unit_id": 300}, "unit_id"),
        ({"unit_id": 0}, "broadcast"),
        ({"setpoint_address": 65533}, "room for 6"),
        # 100 counts/kPa against a board whose 65535 counts are 250 kPa: "250 kPa" is 95 kPa.
        ({"full_scale_counts": 65535}, "disagrees with the board's full scale"),
        # 262 counts/kPa against a board at 100: "250 kPa" would be 655 kPa on the board.
        ({"counts_per_kpa": 262.0}, "disagrees with the board's full scale"),
        ({"full_scale_counts": 25000, "register_bits": 12}, "12-bit"),
    ],
)
def test_maps_that_cannot_hold_the_range_are_refused(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        RegisterMap(**kwargs)


@given(
    values=st.lists(
        st.floats(allow_nan=False, allow_infinity=True, width=64), min_size=6, max_size=6
    ),
    limit=st.floats(min_value=0.0, max_value=PRESSURE_CEILING_KPA * 4, allow_nan=False),
    counts_per_kpa=st.floats(min_value=0.5, max_value=250.0),
)
def test_no_value_ever_converts_above_the_limit(
    values: list[float], limit: float, counts_per_kpa: float
) -> None:
    full_scale = round(PRESSURE_CEILING_KPA * counts_per_kpa)
    mapping = RegisterMap(counts_per_kpa=counts_per_kpa, full_scale_counts=full_scale)
    counts = mapping.kpa_to_counts(values, limit_kpa=limit)
    top = math.floor(min(limit, PRESSURE_CEILING_KPA) * counts_per_kpa)
    assert all(isinstance(c, int) and 0 <= c <= top for c in counts)
    assert all(c / counts_per_kpa <= min(limit, PRESSURE_CEILING_KPA) for c in counts)
    # And on the board's own scale, which may differ from ours by up to one count.
    assert all(mapping.board_kpa(counts) <= min(limit, PRESSURE_CEILING_KPA))
    assert mapping.check_counts(counts, limit) == counts


def test_a_scale_that_agrees_within_a_count_still_never_exceeds_the_limit_on_the_board() -> None:
    # 100.003 counts/kPa against 25000 counts = 250 kPa: 0.75 count apart at full scale.
    mapping = RegisterMap(counts_per_kpa=100.003)
    top = mapping.limit_counts(250.0)
    assert top == 25000 and mapping.board_kpa([top])[0] <= 250.0
    assert mapping.limit_counts(120.0) == 12000  # the board's 12000 is exactly 120 kPa


@given(
    count=st.integers(min_value=0, max_value=65535),
    full_scale_counts=st.integers(min_value=1000, max_value=50000),
    full_scale_kpa=st.floats(min_value=200.0, max_value=PRESSURE_CEILING_KPA),
)
def test_one_count_on_the_board_scale_is_the_array_conversion_to_the_bit(
    count: int, full_scale_counts: int, full_scale_kpa: float
) -> None:
    # check_counts and limit_counts judge each count with board_kpa_of: it must be
    # exactly what board_kpa says, or a count at the limit's edge could pass one and not
    # the other.
    mapping = RegisterMap(
        counts_per_kpa=full_scale_counts / full_scale_kpa,
        full_scale_counts=full_scale_counts,
        full_scale_kpa=full_scale_kpa,
    )
    one = mapping.board_kpa_of(count)
    assert type(one) is float
    assert one == float(mapping.board_kpa([count])[0])


def test_check_counts_refuses_anything_above_the_limit_on_either_scale() -> None:
    assert MAP.check_counts([0, 1, 12000, 0, 0, 0], 120.0) == [0, 1, 12000, 0, 0, 0]
    with pytest.raises(ScaleError, match=r"channel 2: 12001 counts is 120\.010 kPa"):
        MAP.check_counts([0, 1, 12001, 0, 0, 0], 120.0)
    with pytest.raises(ScaleError, match=r"above the 250\.0 kPa"):
        MAP.check_counts([65535] * 6, 900.0)
    with pytest.raises(ScaleError, match="not an integer"):
        MAP.check_counts([1.5, 0, 0, 0, 0, 0], 250.0)
    with pytest.raises(ScaleError, match="6 setpoint counts"):
        MAP.check_counts([0] * 5, 250.0)
    with pytest.raises(ScaleError):
        MAP.check_counts([-1, 0, 0, 0, 0, 0], 250.0)


def test_a_board_with_a_smaller_full_scale_caps_every_count_at_it() -> None:
    small = RegisterMap(counts_per_kpa=100.0, full_scale_counts=20000, full_scale_kpa=200.0)
    assert small.limit_counts(250.0) == 20000
    assert small.kpa_to_counts([250.0] * 6, 250.0) == [20000] * 6
    twelve_bit = RegisterMap(counts_per_kpa=16.0, full_scale_counts=4000, register_bits=12)
    assert twelve_bit.kpa_to_counts([250.0] * 6, 250.0) == [4000] * 6
    assert twelve_bit.register_max == 4095
