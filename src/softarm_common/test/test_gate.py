"""The subscriber gate opens only after every count is reached and the settle time passed."""

from __future__ import annotations

import pytest

from softarm_common.ros import gate
from softarm_common.ros.gate import SubscriberGate


class FakePublisher:
    """A publisher of the node's own, with the subscriptions it has matched so far."""

    def __init__(self, topic_name: str, matched: int = 0) -> None:
        self.topic_name = topic_name
        self.matched = matched

    def get_subscription_count(self) -> int:
        return self.matched


class FakeNode:
    """Answers count_subscribers from a dict, as a node answers from the ROS graph."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self.publishers: list[FakePublisher] = []

    def resolve_topic_name(self, topic: str) -> str:
        return {"commands": "pressure_command"}.get(topic, topic)  # one remapping

    def count_subscribers(self, topic: str) -> int:
        return self.counts.get(topic, 0)


def test_gate_waits_for_all_counts_then_settles(monkeypatch: pytest.MonkeyPatch) -> None:
    now = [100.0]
    monkeypatch.setattr(gate.time, "monotonic", lambda: now[0])
    node = FakeNode()
    door = SubscriberGate(node, {"pressure_command": 2, "tip_pose": 2}, settle_s=0.5)
    assert not door.check()
    node.counts["pressure_command"] = 2
    assert not door.check()
    assert door.missing() == {"tip_pose": 0}
    node.counts["tip_pose"] = 2
    assert not door.check()  # counts reached: settling starts now
    now[0] += 0.4
    assert not door.check()
    node.counts["tip_pose"] = 1  # a subscriber left: settling starts over
    assert not door.check()
    node.counts["tip_pose"] = 2
    now[0] += 0.1
    assert not door.check()
    now[0] += 0.5
    assert door.check()
    node.counts.clear()
    assert door.check()  # once open, it stays open


def test_names_are_resolved_with_the_remappings(monkeypatch: pytest.MonkeyPatch) -> None:
    node = FakeNode()
    node.counts["pressure_command"] = 1
    door = SubscriberGate(node, {"commands": 1}, settle_s=0.0)
    assert door.missing() == {} and door.check()


def test_a_subscriber_in_the_graph_counts_once_the_own_publisher_matched_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    now = [100.0]
    monkeypatch.setattr(gate.time, "monotonic", lambda: now[0])
    node = FakeNode()
    writer = FakePublisher("pressure_command", matched=0)
    node.publishers.append(writer)
    node.counts["pressure_command"] = 2  # the valves and the recorder, in the graph
    door = SubscriberGate(node, {"commands": 1}, settle_s=0.5)
    assert not door.check() and door.missing() == {"commands": 0}  # in the graph only
    writer.matched = 1  # the count is reached, the second one is not matched yet
    assert not door.check()
    now[0] += 1.0
    assert not door.check()  # settled, but it would miss the second subscriber's start
    writer.matched = 2  # the match restarts the settle time
    assert not door.check()
    now[0] += 0.4
    assert not door.check()
    now[0] += 0.2
    assert door.check()


def test_a_subscriber_that_never_matches_delays_the_start_only_so_long(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    now = [100.0]
    monkeypatch.setattr(gate.time, "monotonic", lambda: now[0])
    node = FakeNode()
    node.publishers.append(FakePublisher("pressure_command", matched=1))
    node.counts["pressure_command"] = 2  # one of them asks for an incompatible QoS
    door = SubscriberGate(node, {"commands": 1}, settle_s=0.5)
    assert not door.check()
    now[0] += gate.MATCH_GRACE_S - 0.1
    assert not door.check()
    now[0] += 0.2
    assert door.check()


def test_a_gate_that_waits_for_nobody_is_open() -> None:
    assert SubscriberGate(FakeNode(), {"pressure_command": 0}).check()
