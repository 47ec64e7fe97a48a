"""A node's health as plain data (no ROS): level, one-line message, key-values.

The pure modules that judge a node's health return a ``Health``; the node only
publishes it on ``/diagnostics`` (``softarm_common.ros.Diagnostics`` takes the
level as an int). The levels are ``diagnostic_msgs/DiagnosticStatus``'s.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from softarm_common.errors import ConfigError


class Level(enum.IntEnum):
    """Severity of a status, numbered as ``diagnostic_msgs/DiagnosticStatus`` numbers it."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


@dataclass(frozen=True)
class Health:
    """What a node reports about itself once: how bad, in one line, and the details."""

    level: Level
    message: str
    values: dict[str, object] = field(default_factory=dict)


class Holds:
    """The times a periodic check ran late because the process itself was held.

    A loaded computer can leave a node unscheduled for longer than its timeouts; on
    waking, its watch runs before its other threads have read what waited for them in
    the meantime (reports in a socket), so what looks like silence from a device is
    this node's own stall. ``check`` is called from the periodic callback: a gap since
    the previous call longer than ``threshold_s`` (the device timeout it would trip)
    is a hold, counted and returned; the caller then leaves its devices unjudged until
    the backlog has been read.
    """

    def __init__(self, threshold_s: float) -> None:
        if not threshold_s > 0:
            raise ConfigError(f"a hold's threshold must be positive, got {threshold_s} s")
        self.threshold_s = threshold_s
        self.count = 0
        self.longest_s = 0.0
        self._last_s: float | None = None

    def check(self, now_s: float) -> float | None:
        """The hold that ends at ``now_s`` (monotonic s): its length in s, or None."""
        last, self._last_s = self._last_s, now_s
        if last is None or now_s - last <= self.threshold_s:
            return None
        held_s = now_s - last
        self.count += 1
        self.longest_s = max(self.longest_s, held_s)
        return held_s
