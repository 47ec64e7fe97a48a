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
#: Longest wait, once the counts are reached, for the node's own publishers to match
#: every subscriber the graph shows (one with an incompatible QoS never matches).
MATCH_GRACE_S = 3.0


class SubscriberGate:
    """Opens once each topic has at least its number of subscribers, held for settling.

    ``wanted`` maps topic names to counts; names are resolved as the node's own
    publishers resolve them (namespace and remapping rules). A subscriber counts once
    the node's own publishers on its topic (if any) have matched it; the gate then
    also waits for them to match every other subscriber the graph shows (at most
    ``MATCH_GRACE_S``), so that a second subscriber is not left out of the start.
    """

    def __init__(self, node: Node, wanted: Mapping[str, int], settle_s: float = SETTLE_S) -> None:
        self._node = node
        self._wanted = dict(wanted)
        self._settle_s = settle_s
        self._since: float | None = None
        self._reached: float | None = None
        self._counts: dict[str, tuple[int, int]] = {}
        self.open = not any(count > 0 for count in self._wanted.values())

    def missing(self) -> dict[str, int]:
        """Topics still short of subscribers, with how many they have."""
        self._counts = {topic: self._count(topic) for topic in self._wanted}
        return {t: n for t, (_g, n) in self._counts.items() if n < self._wanted[t]}

    def _count(self, topic: str) -> tuple[int, int]:
        """(subscribers in the graph, of them matched by the node's own publishers)."""
        name = self._node.resolve_topic_name(topic)
        graph = self._node.count_subscribers(name)
        matched = [
            p.get_subscription_count() for p in self._node.publishers if p.topic_name == name
        ]
        return graph, min([graph, *matched])

    def check(self) -> bool:
        """Return True once the gate is open (it stays open)."""
        if self.open:
            return True
        before = self._counts
        if self.missing():
            self._since = self._reached = None
            return False
        now = time.monotonic()
        if self._reached is None:
            self._reached = now
        if self._since is None or self._counts != before:
            self._since = now
        all_matched = all(matched >= graph for graph, matched in self._counts.values())
        self.open = now - self._since >= self._settle_s and (
            all_matched or now - self._reached >= MATCH_GRACE_S
        )
        return self.open
