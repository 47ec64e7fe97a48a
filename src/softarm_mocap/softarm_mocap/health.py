"""The mocap node's health, without ROS: connection, per-body rates and freshness, counts.

ERROR while the VRPN client is not connected; WARN when a body the tip pose needs
is stale or reports below ``RATE_WARN_FRACTION`` of the expected rate (the capture
rate set in XINGYING); OK ("tracking") otherwise. The key-values give every body's
rate, validity, drops by reason and stale events, and the node's counters.
"""

from __future__ import annotations

from dataclasses import dataclass

from softarm_common.health import Health, Holds, Level
from softarm_mocap.bodies import BodyTracker
from softarm_mocap.vrpn import ConnectionState, VrpnClient
from softarm_mocap.vrpn.client import ClientStats

#: A body below this fraction of the expected rate makes the health WARN.
RATE_WARN_FRACTION = 0.8


@dataclass(frozen=True)
class ClientStatus:
    """A snapshot of the VRPN client: where it talks to, its state and its counters."""

    state: ConnectionState
    host: str
    port: int
    last_error: str
    senders_seen: dict[str, int]
    stats: ClientStats

    @classmethod
    def of(cls, client: VrpnClient) -> ClientStatus:
        """Take the snapshot (the client's thread keeps running)."""
        return cls(
            client.state,
            client.host,
            client.port,
            client.last_error,
            client.senders_seen,
            client.stats,
        )


def mocap_health(
    client: ClientStatus,
    tracker: BodyTracker,
    now_s: float,
    *,
    expected_hz: float,
    published: int,
    no_clock: int,
    stamp_restarts: int = 0,
    holds: Holds | None = None,
) -> Health:
    """Judge the stream at ``now_s`` (monotonic s); ``expected_hz`` 0 checks no rate.

    Each body's rate is measured since the previous call (``BodyState.rate_hz``), so
    call this once per reporting period. ``published`` counts tip poses published,
    ``no_clock`` poses dropped before the node's clock had a time, ``stamp_restarts``
    the server-clock offset's restarts (where server stamps jump), ``holds`` the times
    the node itself was held past the stale timeout (a loaded computer).
    """
    stats = client.stats
    values: dict[str, object] = {
        "connection": client.state.value,
        "server": f"{client.host}:{client.port}",
        "last_error": client.last_error,
        "senders_seen": ", ".join(f"{n}:{c}" for n, c in client.senders_seen.items()),
        "reconnects": max(stats.connects - 1, 0),
        "decoder_rejected": stats.rejected,
        "decoder_unknown": stats.unknown,
    }
    problems = []
    slow = []
    names = list(dict.fromkeys([*tracker.required, *tracker.bodies]))
    dropped = stale_events = 0
    for name in names:
        body = tracker.body(name)
        rate = body.rate_hz(now_s)
        values[f"{name}.rate_hz"] = "" if rate is None else f"{rate:.1f}"
        values[f"{name}.expected_hz"] = expected_hz
        values[f"{name}.valid"] = body.valid
        values[f"{name}.dropped"] = body.dropped_total
        for reason, count in body.dropped.items():
            values[f"{name}.dropped.{reason}"] = count
        values[f"{name}.stale"] = body.stale
        values[f"{name}.stale_events"] = body.stale_events
        dropped += body.dropped_total
        stale_events += body.stale_events
        if name in tracker.required and body.stale:
            problems.append(f"{name} stale")
        elif (
            name in tracker.required
            and rate is not None
            and expected_hz > 0
            and rate < RATE_WARN_FRACTION * expected_hz
        ):
            slow.append(f"{name} at {rate:.0f} Hz of {expected_hz:.0f}")
    problems += slow
    values["slow"] = "; ".join(slow)
    values["dropped"] = dropped
    values["stale_events"] = stale_events
    values["tip_without_base"] = tracker.tip_without_base
    values["tip_dropped.out_of_reach"] = tracker.tip_out_of_reach
    values["max_reach_m"] = tracker.max_reach_m
    values["other_sensors"] = tracker.other_sensors
    values["tip_published"] = published
    values["no_clock"] = no_clock
    values["stamp_restarts"] = stamp_restarts
    if holds is not None:
        values["held_events"] = holds.count
        values["longest_hold_s"] = round(holds.longest_s, 3)
    if client.state is not ConnectionState.CONNECTED:
        return Health(Level.ERROR, f"{client.state.value}: {client.last_error}", values)
    if problems:
        return Health(Level.WARN, "; ".join(problems), values)
    return Health(Level.OK, "tracking", values)
