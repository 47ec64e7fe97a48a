"""Message rate over a sliding window of arrival times, as ``topic hz`` prints it.

No rclpy in this module.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from dataclasses import dataclass


@dataclass(frozen=True)
class RateStats:
    """Rate over the last ``window`` intervals; interval figures in seconds."""

    rate_hz: float
    min_s: float
    max_s: float
    std_s: float
    window: int

    def format(self) -> str:
        """The two lines ``ros2 topic hz`` prints."""
        return (
            f"average rate: {self.rate_hz:.3f}\n"
            f"\tmin: {self.min_s:.3f}s max: {self.max_s:.3f}s "
            f"std dev: {self.std_s:.5f}s window: {self.window}"
        )


class RateWindow:
    """Arrival times of the last ``window + 1`` messages, giving ``window`` intervals."""

    def __init__(self, window: int = 10_000) -> None:
        if window < 1:
            raise ValueError(f"window {window}: need at least 1 interval")
        self._times: deque[float] = deque(maxlen=window + 1)

    def add(self, time_s: float) -> None:
        """Record one arrival at ``time_s`` (a monotonic clock, seconds)."""
        self._times.append(time_s)

    def stats(self) -> RateStats | None:
        """The figures so far, or None before two messages arrived."""
        if len(self._times) < 2:
            return None
        times = list(self._times)
        intervals = [b - a for a, b in itertools.pairwise(times)]
        mean = (times[-1] - times[0]) / len(intervals)
        variance = sum((d - mean) ** 2 for d in intervals) / len(intervals)
        return RateStats(
            rate_hz=1.0 / mean if mean > 0 else math.inf,
            min_s=min(intervals),
            max_s=max(intervals),
            std_s=math.sqrt(variance),
            window=len(intervals),
        )
