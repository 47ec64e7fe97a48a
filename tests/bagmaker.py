"""Writing small rosbag2 MCAP bags with known content, for the bag CLI tests.

Uses ``rosbags`` (no ROS needed), so both the pure tests and the ROS tests
make their bags the same way: ``std_msgs/msg/String`` messages at chosen log
times, each topic with chosen offered QoS.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer

from softarm_bag import typestore

TYPESTORE = typestore()
STRING = "std_msgs/msg/String"
_INFINITE = QosTime(2147483647, 4294967295)


def qos(*, reliable: bool = True, transient: bool = False, depth: int = 10) -> Qos:
    """One offered QoS profile as rosbags writes it."""
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
        QosDurability.TRANSIENT_LOCAL if transient else QosDurability.VOLATILE,
        _INFINITE,
        _INFINITE,
        QosLiveliness.AUTOMATIC,
        _INFINITE,
        False,
    )


def wire(cdr: bytes) -> bytes:
    """``cdr`` as it crosses DDS, and so as a recorder stores it: padded to 4 bytes."""
    return cdr + b"\x00" * (-len(cdr) % 4)


def string_cdr(text: str) -> bytes:
    """The wire bytes of a ``std_msgs/msg/String``."""
    message = TYPESTORE.types[STRING](data=text)
    return wire(bytes(TYPESTORE.serialize_cdr(message, STRING)))


def periodic(
    topic: str, hz: float, count: int, start_ns: int = 1_000_000_000
) -> list[tuple[int, bytes]]:
    """``count`` String messages ``topic #i`` at ``hz``, from ``start_ns``."""
    period = round(1e9 / hz)
    return [(start_ns + i * period, string_cdr(f"{topic} #{i}")) for i in range(count)]


def write_bag(
    path: Path,
    streams: Mapping[str, Sequence[tuple[int, bytes]]],
    *,
    offered: Mapping[str, Sequence[Qos]] | None = None,
    lost: Mapping[str, int] | None = None,
) -> Path:
    """A version-9 MCAP bag at ``path`` with one topic per entry of ``streams``.

    Each topic is a String topic; its offered QoS is ``offered[topic]``, or one
    reliable volatile depth-10 publisher if not given.
    """
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {
            topic: writer.add_connection(
                topic,
                STRING,
                typestore=TYPESTORE,
                offered_qos_profiles=list((offered or {}).get(topic, [qos()])),
            )
            for topic in streams
        }
        merged = sorted((t, topic, raw) for topic, items in streams.items() for t, raw in items)
        for stamp, topic, raw in merged:
            writer.write(connections[topic], stamp, raw)
        if lost is not None:
            writer.set_custom_data("softarm_lost_messages", json.dumps(dict(lost)))
    return path


def mcap_file(bag: Path) -> Path:
    """The one ``.mcap`` file of a bag written by ``write_bag``."""
    (file,) = sorted(bag.glob("*.mcap"))
    return file
