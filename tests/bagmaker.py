"""Writing small rosbag2 MCAP bags with known content, for the bag CLI tests.

Uses ``rosbags`` (no ROS needed), so both the pure tests and the ROS tests
make their bags the same way: ``std_msgs/msg/String`` messages at chosen log
times, each topic with chosen offered QoS.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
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


#: One frame of a synthetic campaign bag: what the valves and the mocap said in it.
CAMPAIGN_NS = "/softarm"
S = 1_000_000_000


def _header(ns: int, frame: str = "softarm_base"):
    t = TYPESTORE.types
    return t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=ns // S, nanosec=ns % S), frame_id=frame
    )


def campaign_bag(
    path: Path,
    commands: Sequence[tuple[int, Sequence[float]]],
    states: Sequence[tuple[int, Sequence[float], Sequence[float], bool, int]],
    poses: Sequence[tuple[int, Sequence[float]]],
    *,
    report: Mapping | None = None,
    arm: Mapping | None = None,
) -> Path:
    """A campaign bag: ``pressure_command`` (stamp, six kPa), ``valve_state`` (stamp,
    applied, measured, enabled, status), ``tip_pose`` (stamp, xyz), and optionally the
    collector's ``campaign_report`` (JSON in a String)."""
    from softarm_bag import BagWriter, TopicInfo
    from softarm_common.qos import qos_profile

    t = TYPESTORE.types
    from softarm_sim import SimulatorConfig

    record = dict(arm) if arm else SimulatorConfig.default().record(0)
    custom = {"softarm_arm_config": json.dumps(record)}
    writer = BagWriter(path, custom_data=custom)
    types = {
        "pressure_command": "softarm_msgs/msg/PressureCommand",
        "valve_state": "softarm_msgs/msg/ValveState",
        "tip_pose": "geometry_msgs/msg/PoseStamped",
        "campaign_report": STRING,
    }
    for topic, msgtype in types.items():
        writer.add_topic(TopicInfo(f"{CAMPAIGN_NS}/{topic}", msgtype, [qos_profile()]))
    messages = []
    for ns, kpa in commands:
        msg = t[types["pressure_command"]](header=_header(ns), pressure_kpa=np.asarray(kpa, float))
        messages.append((ns, "pressure_command", msg))
    for ns, applied, measured, enabled, status in states:
        msg = t[types["valve_state"]](
            header=_header(ns),
            commanded_kpa=np.asarray(applied, float),
            measured_kpa=np.asarray(measured, float),
            enabled=enabled,
            status=status,
            detail="synthetic",
        )
        messages.append((ns, "valve_state", msg))
    for ns, xyz in poses:
        msg = t[types["tip_pose"]](
            header=_header(ns),
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]),
                orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
        )
        messages.append((ns, "tip_pose", msg))
    if report is not None:
        end = max(ns for ns, _ in commands) + S
        messages.append((end, "campaign_report", t[STRING](data=json.dumps(dict(report)))))
    for ns, topic, msg in sorted(messages, key=lambda m: m[0]):
        data = bytes(TYPESTORE.serialize_cdr(msg, types[topic]))
        writer.write(f"{CAMPAIGN_NS}/{topic}", wire(data), ns, ns)
    writer.close()
    return path


def chunk_offsets(file: Path) -> list[tuple[int, int]]:
    """(offset, length) of every chunk record of ``file``'s data section."""
    data = file.read_bytes()
    pos, found = 8, []
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if opcode == 0x06:
            found.append((pos, length))
        if opcode in (0x02, 0x0F):  # the footer, the data end
            break
        pos += 9 + length
    return found
