"""A periodic command schedule without ROS: which step is due, on a clock in nanoseconds.

The collector and the inverse controller both send one command per period, step
``k`` at ``first_ns + (k - start_step) * period_ns`` where ``first_ns`` is the clock
reading when the schedule started. Due times are anchored to that first reading,
never to when the previous step actually went out, so a late tick delays one send
but not the ones after it (no drift). At most one step is due at a time and a step
is due until it is marked sent, so a tick that comes late by several periods
catches up one step per tick instead of skipping steps or sending one twice.
A finite schedule is finished once the period of its last step has passed too (its
result has been measured). ``start_step`` resumes an interrupted run at step ``k``.

``ClockWatch`` tells a step of the clock from time passing. On a real arm the node's
clock is the system clock, which NTP or an operator may step during a run: a schedule
anchored on it would send a burst of steps after a step forward, or fall silent after
a step back, until ``shift`` moves it by the step.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from softarm_common.errors import ConfigError

NS_PER_S = 1_000_000_000

#: A clock that gains or loses more than this on the steady clock between two looks
#: has stepped (ns).
CLOCK_STEP_TOLERANCE_NS = NS_PER_S // 2


class ClockWatch:
    """How far a wall clock stepped between two looks, judged against the steady clock.

    Only for a clock that should run at the steady clock's rate: simulated time runs at
    its own (lock-step, faster than real time), so nodes under ``use_sim_time`` do
    without it.
    """

    def __init__(
        self,
        tolerance_ns: int = CLOCK_STEP_TOLERANCE_NS,
        steady_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.tolerance_ns = tolerance_ns
        self._steady_ns = steady_ns
        self._last: tuple[int, int] | None = None
        #: Steps seen so far.
        self.steps = 0

    def step_ns(self, now_ns: int) -> int:
        """How far the clock stepped since the last look (0 if it kept time)."""
        steady = self._steady_ns()
        last, self._last = self._last, (now_ns, steady)
        if last is None:
            return 0
        step = (now_ns - last[0]) - (steady - last[1])
        if abs(step) <= self.tolerance_ns:
            return 0
        self.steps += 1
        return step


class PeriodicSchedule:
    """Steps ``start_step`` to ``stop_step - 1`` (``None``: no end), one every ``period_ns``."""

    def __init__(self, period_ns: int, *, start_step: int = 0, stop_step: int | None = None):
        if period_ns <= 0:
            raise ConfigError(f"a schedule's period must be positive, got {period_ns} ns")
        if start_step < 0:
            raise ConfigError(f"a schedule's first step must be >= 0, got {start_step}")
        self.period_ns = int(period_ns)
        self.start_step = start_step
        self.stop_step = stop_step
        #: Clock reading when the schedule started (None: not started).
        self.first_ns: int | None = None
        #: The step to send next.
        self.next_step = start_step

    @classmethod
    def every(
        cls, period_s: float, *, start_step: int = 0, stop_step: int | None = None
    ) -> PeriodicSchedule:
        """A schedule with a period in seconds (rounded to the nearest nanosecond)."""
        return cls(round(period_s * NS_PER_S), start_step=start_step, stop_step=stop_step)

    @property
    def started(self) -> bool:
        """Whether ``start`` has anchored the schedule on the clock."""
        return self.first_ns is not None

    @property
    def exhausted(self) -> bool:
        """Whether every step has been sent (a finite schedule only)."""
        return self.stop_step is not None and self.next_step >= self.stop_step

    @property
    def sent(self) -> int:
        """Steps sent since the start (or since resuming)."""
        return self.next_step - self.start_step

    @property
    def remaining(self) -> int | None:
        """Steps still to send (None: no end)."""
        return None if self.stop_step is None else max(self.stop_step - self.next_step, 0)

    def start(self, now_ns: int) -> None:
        """Anchor the schedule: the first step is due at ``now_ns``."""
        if self.first_ns is not None:
            raise RuntimeError(f"the schedule already started at {self.first_ns} ns")
        self.first_ns = int(now_ns)

    def shift(self, delta_ns: int) -> None:
        """Move every due time by ``delta_ns`` (the clock stepped by that much)."""
        if self.first_ns is not None:
            self.first_ns += int(delta_ns)

    def due_ns(self, step: int) -> int:
        """When ``step`` is (or was) due on the clock."""
        if self.first_ns is None:
            raise RuntimeError("the schedule has not started: call start(now_ns) first")
        return self.first_ns + (step - self.start_step) * self.period_ns

    @property
    def next_due_ns(self) -> int | None:
        """When the next step is due; for an exhausted schedule, when it finishes."""
        return None if self.first_ns is None else self.due_ns(self.next_step)

    def due(self, now_ns: int) -> int | None:
        """The step to send at ``now_ns``, or None (not started, not yet due, or all sent).

        It stays due until ``advance`` marks it sent.
        """
        if self.first_ns is None or self.exhausted or now_ns < self.due_ns(self.next_step):
            return None
        return self.next_step

    def advance(self) -> int:
        """Mark the due step sent; return it."""
        if self.exhausted:
            raise RuntimeError(f"all steps up to {self.stop_step} were already sent")
        step = self.next_step
        self.next_step += 1
        return step

    def finished(self, now_ns: int) -> bool:
        """Whether every step is sent and the last one's period has passed at ``now_ns``."""
        return (
            self.first_ns is not None and self.exhausted and now_ns >= self.due_ns(self.next_step)
        )
