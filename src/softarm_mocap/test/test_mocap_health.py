"""The mocap node's health from the client's state and the bodies' freshness, without ROS."""

from __future__ import annotations

import math

from softarm_common.health import Level
from softarm_mocap.bodies import BodyTracker
from softarm_mocap.frames import WorldFrame
from softarm_mocap.health import ClientStatus, mocap_health
from softarm_mocap.vrpn import ConnectionState
from softarm_mocap.vrpn.client import ClientStats

Q = (0.0, 0.0, 0.0, 1.0)


def client(state: ConnectionState = ConnectionState.CONNECTED, **stats: int) -> ClientStatus:
    return ClientStatus(
        state,
        "10.0.0.2",
        3883,
        "connection refused" if state is not ConnectionState.CONNECTED else "",
        {"Tip": 12, "Base": 10},
        ClientStats(**stats),
    )


def tracker() -> BodyTracker:
    return BodyTracker(WorldFrame(1.0, "z"), "Tip", "Base", stale_timeout_s=0.5)


def stream(bodies: BodyTracker, names: tuple[str, ...], hz: float, t0: float, t1: float) -> None:
    n = round((t1 - t0) * hz)
    for k in range(n):
        for name in names:
            bodies.update(name, 0, (0.0, 0.0, 0.3), Q, t0 + k / hz)


def health(bodies: BodyTracker, now_s: float, status: ClientStatus | None = None, hz=100.0):
    return mocap_health(status or client(), bodies, now_s, expected_hz=hz, published=7, no_clock=2)


def test_a_connected_stream_at_rate_is_tracking() -> None:
    bodies = tracker()
    stream(bodies, ("Tip", "Base"), 100.0, 0.0, 1.0)
    first = health(bodies, 1.0, client(connects=3, rejected=4, unknown=5))
    assert first.level == Level.OK and first.message == "tracking"
    values = first.values
    assert values["connection"] == "connected" and values["server"] == "10.0.0.2:3883"
    assert values["senders_seen"] == "Tip:12, Base:10"
    assert (values["reconnects"], values["decoder_rejected"], values["decoder_unknown"]) == (
        2,
        4,
        5,
    )
    assert values["Tip.rate_hz"] == ""  # no rate before a second look
    assert values["Tip.expected_hz"] == 100.0 and values["Tip.valid"] == 100
    assert (values["tip_published"], values["no_clock"]) == (7, 2)
    stream(bodies, ("Tip", "Base"), 100.0, 1.0, 2.0)
    second = health(bodies, 2.0)
    assert second.values["Tip.rate_hz"] == "100.0" and second.level == Level.OK


def test_not_connected_is_an_error_whatever_the_bodies() -> None:
    bodies = tracker()
    stream(bodies, ("Tip", "Base"), 100.0, 0.0, 1.0)
    result = health(bodies, 1.0, client(ConnectionState.DISCONNECTED))
    assert result.level == Level.ERROR
    assert result.message == "disconnected: connection refused"
    assert result.values["connection"] == "disconnected"


def test_a_stale_required_body_warns_and_an_extra_one_does_not() -> None:
    bodies = tracker()
    stream(bodies, ("Tip", "Base", "Wand"), 100.0, 0.0, 1.0)
    stream(bodies, ("Tip", "Base"), 100.0, 1.0, 3.0)
    assert [b.name for b in bodies.newly_stale(3.0, 0.0)] == ["Wand"]
    assert health(bodies, 3.0).level == Level.OK  # Wand is not needed for the tip
    assert [b.name for b in bodies.newly_stale(4.0, 0.0)] == ["Tip", "Base"]
    result = health(bodies, 4.0)
    assert result.level == Level.WARN and result.message == "Tip stale; Base stale"
    assert result.values["Tip.stale"] is True and result.values["stale_events"] == 3


def test_a_required_body_below_the_rate_warns_unless_no_rate_is_expected() -> None:
    bodies = tracker()
    stream(bodies, ("Tip", "Base"), 100.0, 0.0, 1.0)
    health(bodies, 1.0)
    stream(bodies, ("Base",), 100.0, 1.0, 2.0)
    stream(bodies, ("Tip",), 50.0, 1.0, 2.0)
    result = health(bodies, 2.0)
    assert result.level == Level.WARN and result.message == "Tip at 50 Hz of 100"
    assert result.values["slow"] == "Tip at 50 Hz of 100"  # what the node logs
    # 80 % of the expected rate is still fine; 0 expected checks nothing.
    stream(bodies, ("Tip", "Base"), 80.0, 2.0, 3.0)
    fine = health(bodies, 3.0)
    assert fine.level == Level.OK and fine.values["slow"] == ""
    stream(bodies, ("Tip", "Base"), 10.0, 3.0, 4.0)
    assert health(bodies, 4.0, hz=0.0).level == Level.OK


def test_dropped_reports_are_counted_by_body_and_reason() -> None:
    bodies = tracker()
    bodies.update("Tip", 0, (math.nan, 0.0, 0.0), Q, 0.0)
    bodies.update("Tip", 0, (0.0, 0.0, 0.3), (0.0, 0.0, 0.0, 0.0), 0.0)
    bodies.update("Base", 0, (math.nan, 0.0, 0.0), Q, 0.0)
    bodies.update("Tip", 1, (0.0, 0.0, 0.3), Q, 0.0)
    values = health(bodies, 0.1).values
    assert values["Tip.dropped"] == 2 and values["Tip.dropped.nan"] == 1
    assert values["Tip.dropped.zero_quaternion"] == 1
    assert values["Base.dropped"] == 1 and values["dropped"] == 3
    assert values["other_sensors"] == 1
