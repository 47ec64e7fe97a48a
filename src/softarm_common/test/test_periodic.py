"""PeriodicSchedule: one step per period, anchored to the start, resumable, no double sends."""

from __future__ import annotations

import pytest

from softarm_common.errors import ConfigError
from softarm_common.periodic import ClockWatch, PeriodicSchedule

S = 1_000_000_000


def send_all(schedule: PeriodicSchedule, ticks: list[int]) -> list[tuple[int, int]]:
    """(step, tick time) of every send when the node looks at the clock at ``ticks``."""
    sent = []
    for now in ticks:
        step = schedule.due(now)
        if step is not None:
            assert schedule.advance() == step
            sent.append((step, now))
    return sent


def test_nothing_is_due_before_the_start_and_the_first_step_is_due_at_it() -> None:
    schedule = PeriodicSchedule.every(3.0, stop_step=3)
    assert schedule.period_ns == 3 * S
    assert not schedule.started and schedule.due(10 * S) is None
    assert schedule.next_due_ns is None
    schedule.start(10 * S)
    assert schedule.due(10 * S) == 0
    assert schedule.due(10 * S) == 0  # due until marked sent
    schedule.advance()
    assert schedule.due(13 * S - 1) is None
    assert schedule.due(13 * S) == 1
    assert schedule.next_due_ns == 13 * S


def test_steps_are_exactly_one_period_apart_whatever_the_tick_jitter() -> None:
    schedule = PeriodicSchedule.every(3.0, stop_step=5)
    schedule.start(1 * S)
    # The node polls every 7 ms (wall) on a clock it does not control.
    ticks = list(range(1 * S, 20 * S, 7_000_000))
    sent = send_all(schedule, ticks)
    assert [step for step, _ in sent] == [0, 1, 2, 3, 4]
    assert [schedule.due_ns(step) for step, _ in sent] == [(1 + 3 * k) * S for k in range(5)]
    # Each went out at the first tick at or after its due time.
    for step, now in sent:
        assert 0 <= now - schedule.due_ns(step) < 7_000_000


def test_a_late_tick_neither_drifts_nor_skips_nor_sends_twice() -> None:
    schedule = PeriodicSchedule(3 * S, stop_step=6)
    schedule.start(0 + 5)
    # Step 1 is 2.5 periods late; the ticks after it come every millisecond.
    ticks = [5, 3 * S + 5 + int(4.5 * S), *[int(7.5 * S) + 5 + k * 1_000_000 for k in range(1, 5)]]
    sent = send_all(schedule, ticks)
    # Late steps 1 and 2 catch up one per tick; step 3 waits for its own time.
    assert [step for step, _ in sent] == [0, 1, 2]
    assert schedule.next_due_ns == 9 * S + 5  # still anchored to the start: no drift
    assert schedule.due(9 * S + 4) is None
    assert schedule.due(9 * S + 5) == 3


def test_a_finite_schedule_finishes_one_period_after_its_last_step() -> None:
    schedule = PeriodicSchedule(2 * S, stop_step=2)
    schedule.start(0)
    send_all(schedule, [0, 2 * S])
    assert schedule.exhausted and schedule.remaining == 0
    assert schedule.due(10 * S) is None  # nothing more to send
    assert not schedule.finished(4 * S - 1)
    assert schedule.finished(4 * S)
    with pytest.raises(RuntimeError, match="already sent"):
        schedule.advance()


def test_resuming_at_step_k_sends_k_first_at_the_start() -> None:
    schedule = PeriodicSchedule(3 * S, start_step=7, stop_step=10)
    assert schedule.remaining == 3
    schedule.start(100 * S)
    sent = send_all(schedule, [100 * S, 103 * S, 106 * S, 109 * S])
    assert sent == [(7, 100 * S), (8, 103 * S), (9, 106 * S)]
    assert schedule.sent == 3
    assert schedule.finished(109 * S)


def test_resuming_past_the_end_has_nothing_to_send() -> None:
    schedule = PeriodicSchedule(S, start_step=12, stop_step=12)
    assert schedule.exhausted and schedule.remaining == 0


def test_an_endless_schedule_never_finishes() -> None:
    schedule = PeriodicSchedule(S)
    schedule.start(0)
    assert len(send_all(schedule, [k * S for k in range(1000)])) == 1000
    assert schedule.remaining is None and not schedule.finished(10**6 * S)


def test_due_times_are_integer_multiples_of_the_period() -> None:
    schedule = PeriodicSchedule.every(0.1)
    schedule.start(0)
    # 0.1 s is not a binary fraction, but the due times add whole nanoseconds.
    assert schedule.due_ns(10**6) == 10**6 * 100_000_000


def test_misuse_is_refused_with_a_reason() -> None:
    with pytest.raises(ConfigError, match="period must be positive"):
        PeriodicSchedule(0)
    with pytest.raises(ConfigError, match="first step"):
        PeriodicSchedule(S, start_step=-1)
    schedule = PeriodicSchedule(S)
    with pytest.raises(RuntimeError, match="not started"):
        schedule.due_ns(0)
    schedule.start(5)
    with pytest.raises(RuntimeError, match="already started"):
        schedule.start(6)


def test_a_clock_step_is_told_from_time_passing_and_the_schedule_moves_with_it() -> None:
    steady = [0]
    watch = ClockWatch(tolerance_ns=S // 2, steady_ns=lambda: steady[0])
    wall = [1_700_000_000 * S]

    def look(steady_s: float, wall_s: float) -> int:
        steady[0] += round(steady_s * S)
        wall[0] += round(wall_s * S)
        return watch.step_ns(wall[0])

    schedule = PeriodicSchedule(3 * S)
    schedule.start(wall[0])
    start = wall[0]
    assert look(0, 0) == 0  # the first look has nothing to compare with
    assert look(2.0, 2.0) == 0  # time passes on both clocks
    assert look(0.1, 0.4) == 0  # NTP slewing, or a late look: within the tolerance
    schedule.advance()  # step 0 went out
    # NTP steps the wall clock 60 s forward between two looks 50 ms apart.
    step = look(0.05, 60.05)
    assert step == 60 * S and watch.steps == 1
    schedule.shift(step)
    # Step 1 stays one period after step 0 on the new clock: no burst of steps.
    assert schedule.due(wall[0]) is None
    assert schedule.due_ns(1) == start + 63 * S
    # A step back as far: step 1 is not put off by a minute either.
    back = look(0.05, -59.95)
    assert back == -60 * S and watch.steps == 2
    schedule.shift(back)
    assert schedule.due_ns(1) == start + 3 * S
