"""How long the disk under a bag lasts: its free space, how fast that falls, when to stop.

A ten-hour campaign at 360 Hz writes gigabytes. A recorder that runs into a full disk
gets ``ENOSPC`` in the middle of a chunk and leaves a bag that needs ``bag_recover``;
one that stops at a floor of free space closes its bag complete. ``DiskWatch`` judges
the filesystem a bag is written to: free space below ``min_free_bytes`` is ``full``
(finish the bag now), a fall that reaches that floor within ``warn_s`` at the rate of
the last ``window_s`` is ``low`` (tell the operator while there is time to act). The
rate is the filesystem's, so whatever else writes to the disk counts too.
"""

from __future__ import annotations

import shutil
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol

_MB = 1_000_000
#: Shortest span of samples a rate is taken over, s: two reads a moment apart say little.
_MIN_RATE_SPAN_S = 5.0


class _Usage(Protocol):
    @property
    def free(self) -> int: ...


@dataclass(frozen=True)
class DiskReport:
    """The free space under a bag, and how long until it reaches the floor."""

    free_bytes: int
    min_free_bytes: int
    #: Seconds until the floor at the recent rate; None while the free space is not falling.
    seconds_left: float | None
    status: Literal["ok", "low", "full"]
    directory: Path

    def line(self) -> str:
        """One line for a log or a diagnostic message."""
        free = f"{self.free_bytes / _MB:.0f} MB free on the disk of {self.directory}"
        if self.status == "full":
            return f"{free}, below min_free_mb {self.min_free_bytes / _MB:g}"
        if self.seconds_left is None:
            return free
        return (
            f"{free}: down to min_free_mb {self.min_free_bytes / _MB:g} in "
            f"{self.seconds_left / 60:.0f} min at the rate of the last minute"
        )


class DiskWatch:
    """Judges the disk ``directory`` is on each time ``check`` is called."""

    def __init__(
        self,
        directory: Path,
        min_free_bytes: int,
        warn_s: float,
        *,
        window_s: float = 60.0,
        usage: Callable[[Path], _Usage] = shutil.disk_usage,
    ) -> None:
        self.directory = Path(directory)
        self.min_free_bytes = int(min_free_bytes)
        self.warn_s = float(warn_s)
        self.window_s = float(window_s)
        self._usage = usage
        self._samples: deque[tuple[float, int]] = deque()

    def free_bytes(self) -> int:
        """Free space a process without root can use, bytes (``OSError`` if unreadable).

        Read where the directory is or, before it is made, where it will be made.
        """
        where = self.directory
        while not where.exists() and where != where.parent:
            where = where.parent
        return int(self._usage(where).free)

    def check(self, now_s: float) -> DiskReport:
        """Read the free space at ``now_s`` (any monotonic clock, s) and judge it."""
        free = self.free_bytes()
        samples = self._samples
        samples.append((now_s, free))
        # Keep one sample at least a window old, so the rate spans the whole window.
        while len(samples) > 2 and now_s - samples[1][0] >= self.window_s:
            samples.popleft()
        first_s, first_free = samples[0]
        span_s = now_s - first_s
        seconds_left = None
        if span_s >= _MIN_RATE_SPAN_S and first_free > free:
            rate = (first_free - free) / span_s
            seconds_left = max(0.0, (free - self.min_free_bytes) / rate)
        if free < self.min_free_bytes:
            status = "full"
        elif seconds_left is not None and seconds_left < self.warn_s:
            status = "low"
        else:
            status = "ok"
        return DiskReport(free, self.min_free_bytes, seconds_left, status, self.directory)
