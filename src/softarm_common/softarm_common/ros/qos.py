"""The QoS of each topic, as the architecture fixes it, and rclpy <-> ``QosSpec``.

``softarm_common.qos`` reads and writes QoS as rosbag2 records it; this module is
the only place that turns those descriptions into rclpy profiles (``to_rclpy``)
and a discovered publisher's rclpy profile back into one (``offered_qos``).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

from rclpy.duration import Duration
from rclpy.publisher import Publisher
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

from softarm_common.qos import INFINITE_NS, QosSpec, qos_profile

#: ``pressure_command``: every command counts, so reliable, depth 10.
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE
)

#: ``valve_state``, ``controller_state``, ``target``: reliable state streams.
STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE
)

#: ``tip_pose``: sensor data (best effort, shallow) by default.
POSE_QOS = qos_profile_sensor_data

_HISTORY = {"keep_last": HistoryPolicy.KEEP_LAST, "keep_all": HistoryPolicy.KEEP_ALL}
_RELIABILITY = {
    "reliable": ReliabilityPolicy.RELIABLE,
    "best_effort": ReliabilityPolicy.BEST_EFFORT,
}
_DURABILITY = {
    "volatile": DurabilityPolicy.VOLATILE,
    "transient_local": DurabilityPolicy.TRANSIENT_LOCAL,
}
_LIVELINESS = {
    "automatic": LivelinessPolicy.AUTOMATIC,
    "manual_by_topic": LivelinessPolicy.MANUAL_BY_TOPIC,
}


def to_rclpy(spec: QosSpec) -> QoSProfile:
    """The rclpy profile of ``spec`` (unknown or system-default policies: the ROS default)."""
    profile = QoSProfile(
        history=_HISTORY.get(spec.history, HistoryPolicy.KEEP_LAST),
        depth=max(1, spec.depth),
        reliability=_RELIABILITY.get(spec.reliability, ReliabilityPolicy.RELIABLE),
        durability=_DURABILITY.get(spec.durability, DurabilityPolicy.VOLATILE),
        liveliness=_LIVELINESS.get(spec.liveliness, LivelinessPolicy.AUTOMATIC),
    )
    if spec.deadline_ns is not None:
        profile.deadline = Duration(nanoseconds=spec.deadline_ns)
    if spec.lifespan_ns is not None:
        profile.lifespan = Duration(nanoseconds=spec.lifespan_ns)
    if spec.liveliness_lease_ns is not None:
        profile.liveliness_lease_duration = Duration(nanoseconds=spec.liveliness_lease_ns)
    return profile


def offered_qos(profile: QoSProfile) -> dict[str, Any]:
    """Return a publisher's rclpy QoS as rosbag2 metadata v9 records it (``qos_profile``)."""

    def ns(duration: Any) -> int | None:
        value = int(duration.nanoseconds)
        return None if value in (0, INFINITE_NS) else value

    return qos_profile(
        history=profile.history.name.lower(),
        depth=profile.depth,
        reliability=profile.reliability.name.lower(),
        durability=profile.durability.name.lower(),
        liveliness=profile.liveliness.name.lower(),
        deadline_ns=ns(profile.deadline),
        lifespan_ns=ns(profile.lifespan),
        liveliness_lease_ns=ns(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions,
    )


#: How long a stopping node waits for its last messages to be acknowledged, s.
FINAL_DELIVERY_S = 1.0


def wait_delivered(publishers: Iterable[Publisher], timeout_s: float = FINAL_DELIVERY_S) -> None:
    """Hold a stopping node until reliable subscribers have its last messages, or timeout_s.

    A node that exits straight after publishing can take a message still on its way
    with it (its shared-memory segment goes with the process). One deadline covers all
    the publishers, as a node's last state and report go out together.
    """
    deadline = time.monotonic() + timeout_s
    for publisher in publishers:
        left_s = deadline - time.monotonic()
        if left_s <= 0.0:
            return
        publisher.wait_for_all_acked(Duration(nanoseconds=int(left_s * 1e9)))
