"""Holding a command stream until everyone who must hear it can.

A lock-step run is over in seconds, so its first command must wait until the valves
and, when recording, the recorder subscribe to every topic the run is judged by,
including the fake hardware's ``tip_pose`` and ``valve_state``, which this node does
not publish. The gate reads the subscriber counts of those topics from the ROS graph.
A match shows in the graph a moment before the subscriber's side has matched the
publisher, and a volatile subscriber drops what arrives in between, so the gate then
waits until each of its own publishers has matched every subscriber the graph shows
and the counts have held still for a short settle time of wall-clock time:
a second subscriber that is discovered just after the first (the recorder after the
valves, on a loaded machine) restarts the wait instead of missing the first messages.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

from rclpy.node import Node

#: Wall-clock time for the subscribers' side of discovery to finish (loopback: ms).
SETTLE_S = 0.5


class SubscriberGate:
    """Opens once each topic has at least its number of subscribers, held for settling.

    ``wanted`` maps topic names to counts; names are resolved as the node's own
    publishers resolve them (namespace and remapping rules).
    """

    def __init__(self, node: Node, wanted: Mapping[str, int], settle_s: float = SETTLE_S) -> None:
        self._node = node
        self._wanted = dict(wanted)
        self._settle_s = settle_s
        self._since: float | None = None
        self._counts: dict[str, int] = {}
        self.open = not any(count > 0 for count in self._wanted.values())

    def missing(self) -> dict[str, int]:
        """Topics still short of subscribers, with how many they have."""
        self._counts = {topic: self._count(topic) for topic in self._wanted}
        return {t: n for t, n in self._counts.items() if n < self._wanted[t]}

    def _count(self, topic: str) -> int:
        """Subscribers in the graph, and no more than the node's own publishers matched."""
        name = self._node.resolve_topic_name(topic)
        matched = [
            p.get_subscription_count() for p in self._node.publishers if p.topic_name == name
        ]
        return min([self._node.count_subscribers(name), *matched])

    def check(self) -> bool:
        """Return True once the gate is open (it stays open)."""
        if self.open:
            return True
        before = self._counts
        if self.missing():
            self._since = None
            return False
        now = time.monotonic()
        if self._since is None or self._counts != before:
            self._since = now
        self.open = now - self._since >= self._settle_s
        return self.open
