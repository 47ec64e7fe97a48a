"""Playback timing: when each recorded message is due on the monotonic clock.

Every deadline is computed from one anchor (a bag time and the monotonic time
it maps to) and the rate, never by adding up delays, so a late publish does not
push the messages after it and no drift accumulates over a long bag. Pausing
moves the anchor by the time spent paused. No rclpy in this module.
"""

from __future__ import annotations

import math

from softarm_common.errors import SoftarmError

_NS_PER_S = 1_000_000_000


class ScheduleError(SoftarmError, ValueError):
    """A playback rate, offset or clock frequency is unusable."""


def check_rate(rate: float) -> float:
    """Return ``rate`` if it is a usable playback rate (finite and above zero)."""
    if not math.isfinite(rate) or rate <= 0:
        raise ScheduleError(f"--rate {rate}: the playback rate must be a number above 0")
    return float(rate)


def check_clock_hz(hz: float) -> float:
    """Return ``hz`` if it is a usable ``/clock`` frequency (finite and above zero)."""
    if not math.isfinite(hz) or hz <= 0:
        raise ScheduleError(f"--clock {hz}: the /clock frequency must be above 0 Hz")
    return float(hz)


def start_time_ns(bag_start_ns: int, bag_end_ns: int, offset_s: float) -> int:
    """The bag time playback starts at: ``offset_s`` seconds after the bag's first message."""
    if not math.isfinite(offset_s) or offset_s < 0:
        raise ScheduleError(f"--start-offset {offset_s}: the offset must be 0 s or more")
    start = bag_start_ns + round(offset_s * _NS_PER_S)
    if start > bag_end_ns:
        length = (bag_end_ns - bag_start_ns) / _NS_PER_S
        raise ScheduleError(
            f"--start-offset {offset_s} s is past the end of the bag ({length:.3f} s long)"
        )
    return start


class PlaybackClock:
    """Maps bag time (ns) to monotonic seconds at ``rate``, with pause and resume."""

    def __init__(self, rate: float, bag_start_ns: int, wall_start_s: float) -> None:
        self.rate = check_rate(rate)
        self._bag_anchor = bag_start_ns
        self._wall_anchor = wall_start_s
        self._paused_at: float | None = None

    @property
    def paused(self) -> bool:
        """True between ``pause`` and ``resume``."""
        return self._paused_at is not None

    def restart(self, bag_start_ns: int, wall_s: float) -> None:
        """Map ``bag_start_ns`` to ``wall_s`` from now on (a new loop pass)."""
        self._bag_anchor = bag_start_ns
        self._wall_anchor = wall_s
        if self._paused_at is not None:
            self._paused_at = wall_s

    def deadline(self, bag_ns: int) -> float:
        """The monotonic time at which the message stamped ``bag_ns`` is due."""
        return self._wall_anchor + (bag_ns - self._bag_anchor) / _NS_PER_S / self.rate

    def bag_time(self, wall_s: float) -> int:
        """The bag time that monotonic time ``wall_s`` stands for (frozen while paused)."""
        if self._paused_at is not None:
            wall_s = self._paused_at
        return self._bag_anchor + round((wall_s - self._wall_anchor) * self.rate * _NS_PER_S)

    def pause(self, wall_s: float) -> None:
        """Stop the bag's time at ``wall_s``."""
        if self._paused_at is None:
            self._paused_at = wall_s

    def resume(self, wall_s: float) -> None:
        """Let the bag's time run on from where it paused."""
        if self._paused_at is not None:
            self._wall_anchor += wall_s - self._paused_at
            self._paused_at = None

    def toggle(self, wall_s: float) -> bool:
        """Pause if running, resume if paused; return whether it is paused now."""
        if self.paused:
            self.resume(wall_s)
        else:
            self.pause(wall_s)
        return self.paused


class Ticker:
    """Fixed-rate ticks on the monotonic clock (the ``/clock`` publisher's timer).

    Ticks fall on ``start + k * period``; a tick missed while busy is skipped,
    not made up in a burst.
    """

    def __init__(self, hz: float, start_s: float) -> None:
        self.period_s = 1.0 / check_clock_hz(hz)
        self._start = start_s
        self.next_s = start_s

    def due(self, now_s: float) -> bool:
        """True if a tick is due at ``now_s``; then the next tick is the first one after it."""
        if now_s < self.next_s:
            return False
        ticks = math.floor((now_s - self._start) / self.period_s) + 1
        self.next_s = self._start + ticks * self.period_s
        return True
