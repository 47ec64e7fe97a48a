"""Playback timing: deadlines from one anchor, rate, pause, loop, /clock ticks."""

import pytest

from softarm_bag.play.schedule import (
    PlaybackClock,
    ScheduleError,
    Ticker,
    check_rate,
    start_time_ns,
)

S = 1_000_000_000


def test_deadlines_scale_with_rate_and_do_not_drift() -> None:
    clock = PlaybackClock(10.0, bag_start_ns=5 * S, wall_start_s=100.0)
    assert clock.deadline(5 * S) == 100.0
    assert clock.deadline(6 * S) == pytest.approx(100.1)
    # The millionth 1-ms message is due exactly 100 s later at rate 10: no accumulated error.
    assert clock.deadline(5 * S + 1_000_000 * 1_000_000) == pytest.approx(200.0, abs=1e-9)
    assert clock.bag_time(100.25) == 5 * S + 2_500_000_000


def test_pause_freezes_bag_time_and_shifts_later_deadlines() -> None:
    clock = PlaybackClock(1.0, bag_start_ns=0, wall_start_s=0.0)
    clock.pause(2.0)
    assert clock.paused
    assert clock.bag_time(9.0) == 2 * S
    clock.pause(3.0)  # a second pause keeps the first pause time
    clock.resume(7.0)
    assert not clock.paused
    assert clock.deadline(3 * S) == pytest.approx(8.0)
    assert clock.bag_time(8.0) == 3 * S
    assert clock.toggle(9.0) is True and clock.toggle(10.0) is False
    assert clock.deadline(3 * S) == pytest.approx(9.0)


def test_restart_maps_the_start_again_for_a_loop() -> None:
    clock = PlaybackClock(2.0, bag_start_ns=S, wall_start_s=0.0)
    clock.restart(S, 50.0)
    assert clock.deadline(3 * S) == pytest.approx(51.0)


@pytest.mark.parametrize("rate", [0.0, -1.0, float("nan"), float("inf")])
def test_unusable_rates_are_refused(rate: float) -> None:
    with pytest.raises(ScheduleError, match="--rate"):
        check_rate(rate)


def test_start_offset() -> None:
    assert start_time_ns(10 * S, 20 * S, 2.5) == 12_500_000_000
    with pytest.raises(ScheduleError, match="past the end"):
        start_time_ns(10 * S, 20 * S, 11)
    with pytest.raises(ScheduleError, match="0 s or more"):
        start_time_ns(10 * S, 20 * S, -1)


def test_ticker_keeps_its_grid_and_skips_missed_ticks() -> None:
    ticker = Ticker(10.0, start_s=0.0)
    assert ticker.due(0.0)
    assert not ticker.due(0.05)
    assert ticker.due(0.1001)
    assert ticker.next_s == pytest.approx(0.2)
    assert ticker.due(0.75)  # late: one tick, then back on the grid
    assert ticker.next_s == pytest.approx(0.8)
    assert not ticker.due(0.79)
    with pytest.raises(ScheduleError, match="--clock"):
        Ticker(0.0, 0.0)
