"""The subscriber gate opens only after every count is reached and the settle time passed."""

from __future__ import annotations

import pytest

from softarm_common.ros import gate
from softarm_common.ros.gate import SubscriberGate


class FakePublisher:
    def __init__(self) -> None:
        self.count = 0

    def get_subscription_count(self) -> int:
        return self.count


def test_gate_waits_for_all_counts_then_settles(monkeypatch: pytest.MonkeyPatch) -> None:
    now = [100.0]
    monkeypatch.setattr(gate.time, "monotonic", lambda: now[0])
    commands, states = FakePublisher(), FakePublisher()
    door = SubscriberGate([(commands, 2), (states, 1)], settle_s=0.5)
    assert not door.check()
    commands.count = 2
    assert not door.check()  # states still has nobody
    states.count = 1
    assert not door.check()  # counts reached: settling starts now
    now[0] += 0.4
    assert not door.check()
    commands.count = 1  # a subscriber left: settling starts over
    assert not door.check()
    commands.count = 2
    now[0] += 0.1
    assert not door.check()
    now[0] += 0.5
    assert door.check()
    commands.count = 0
    assert door.check()  # once open, it stays open


def test_a_gate_that_waits_for_nobody_is_open() -> None:
    assert SubscriberGate([(FakePublisher(), 0)]).check()
