"""Holding a command stream until its listeners can really hear it.

A publisher counts a subscription as matched as soon as its own side of DDS
discovery is done, which can be a moment before the subscriber's side has matched the
publisher; a volatile subscriber drops what arrives in between. A lock-step campaign
publishes its first commands within milliseconds, so a recorder that had "matched"
could still miss them. The gate opens only once every publisher has its subscriptions
and then a short settle time of wall-clock time has passed.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from rclpy.publisher import Publisher

#: Wall-clock time for the subscribers' side of discovery to finish (loopback: ms).
SETTLE_S = 0.5


class SubscriberGate:
    """Opens once each publisher has at least its number of subscriptions, plus settling."""

    def __init__(
        self, wanted: Sequence[tuple[Publisher, int]], settle_s: float = SETTLE_S
    ) -> None:
        self._wanted = list(wanted)
        self._settle_s = settle_s
        self._since: float | None = None
        self.open = not any(count > 0 for _, count in self._wanted)

    def check(self) -> bool:
        """Return True once the gate is open (it stays open)."""
        if self.open:
            return True
        if not all(p.get_subscription_count() >= n for p, n in self._wanted):
            self._since = None
            return False
        now = time.monotonic()
        if self._since is None:
            self._since = now
        self.open = now - self._since >= self._settle_s
        return self.open
