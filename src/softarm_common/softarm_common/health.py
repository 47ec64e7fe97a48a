"""A node's health as plain data (no ROS): level, one-line message, key-values.

The pure modules that judge a node's health return a ``Health``; the node only
publishes it on ``/diagnostics`` (``softarm_common.ros.Diagnostics`` takes the
level as an int). The levels are ``diagnostic_msgs/DiagnosticStatus``'s.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field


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
