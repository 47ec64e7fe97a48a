"""QoS profiles as rosbag2 records them, and the choice of one to play or subscribe with.

rosbag2 stores each topic's offered QoS profiles (one per publisher seen while
recording) as YAML: in metadata version 9 the values are strings (``keep_last``,
``reliable``, ``transient_local``, ...), in version 8 and before they are the
rmw enum integers. Both are read here into ``QosSpec``, a plain description
that the ROS side (``softarm_common.ros.qos``) turns into an ``rclpy`` profile;
``qos_profile`` and ``dump_qos`` write the version-9 form. No rclpy in this module.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import yaml

from softarm_common.errors import SoftarmError

#: From this many seconds on, a recorded duration means "infinite": rosbag2 has
#: written rmw's infinite both as (2147483647 s, 4294967295 ns) and as INT64_MAX ns.
INFINITE_SEC = 2147483647
#: rmw's infinite duration as rosbag2 Jazzy writes it (INT64_MAX nanoseconds).
INFINITE_NS = 9223372036854775807
INFINITE_DURATION = {"sec": INFINITE_NS // 1_000_000_000, "nsec": INFINITE_NS % 1_000_000_000}

# rmw enum values (rmw/types.h) of the policies, as version-8 metadata stores them.
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {
    0: "system_default",
    1: "reliable",
    2: "best_effort",
    3: "unknown",
    4: "best_available",
}
_DURABILITY = {
    0: "system_default",
    1: "transient_local",
    2: "volatile",
    3: "unknown",
    4: "best_available",
}
_LIVELINESS = {
    0: "system_default",
    1: "automatic",
    3: "manual_by_topic",
    4: "unknown",
    5: "best_available",
}


class QosError(SoftarmError, ValueError):
    """An offered_qos_profiles entry cannot be read."""


@dataclass(frozen=True)
class QosSpec:
    """One QoS profile; durations in nanoseconds, ``None`` meaning infinite (unset)."""

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    liveliness: str = "automatic"
    deadline_ns: int | None = None
    lifespan_ns: int | None = None
    liveliness_lease_ns: int | None = None

    def describe(self) -> str:
        """One short line, as ``bag info`` prints it."""
        if self.history == "keep_last":
            history = f"keep_last({self.depth})"
        else:
            history = self.history if self.history == "keep_all" else f"history {self.history}"
        return f"{self.reliability}, {self.durability}, {history}"


def qos_profile(
    *,
    history: str = "keep_last",
    depth: int = 10,
    reliability: str = "reliable",
    durability: str = "volatile",
    liveliness: str = "automatic",
    deadline_ns: int | None = None,
    lifespan_ns: int | None = None,
    liveliness_lease_ns: int | None = None,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """Return one offered QoS profile in metadata v9 form (policy names as strings).

    ``None`` durations are infinite; ``parse_offered_qos`` reads the result back.
    """

    def duration(ns: int | None) -> dict[str, int]:
        if ns is None:
            return dict(INFINITE_DURATION)
        return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}

    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": duration(deadline_ns),
        "lifespan": duration(lifespan_ns),
        "liveliness": liveliness,
        "liveliness_lease_duration": duration(liveliness_lease_ns),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def dump_qos(profiles: list[dict[str, Any]]) -> str:
    """Return profiles as the YAML string an MCAP channel's ``offered_qos_profiles`` holds."""
    return yaml.safe_dump(profiles, default_flow_style=False, sort_keys=False).strip()


def _policy(value: Any, names: Mapping[int, str], what: str, where: str) -> str:
    if isinstance(value, bool):
        raise QosError(f"{where}: {what} is {value!r}, expected a policy name or number")
    if isinstance(value, int):
        if value not in names:
            raise QosError(f"{where}: {what} {value} is not a known rmw {what} policy")
        return names[value]
    if isinstance(value, str) and value.strip():
        return value.strip().lower()
    raise QosError(f"{where}: {what} is {value!r}, expected a policy name or number")


def _duration_ns(value: Any, what: str, where: str) -> int | None:
    if value is None:
        return None
    if not isinstance(value, Mapping) or "sec" not in value or "nsec" not in value:
        raise QosError(f"{where}: {what} is {value!r}, expected {{sec: S, nsec: N}}")
    sec, nsec = int(value["sec"]), int(value["nsec"])
    if sec >= INFINITE_SEC or (sec, nsec) == (0, 0):
        return None
    return sec * 1_000_000_000 + nsec


def parse_offered_qos(
    source: str | Sequence[Mapping[str, Any]] | None, where: str
) -> list[QosSpec]:
    """Read rosbag2's ``offered_qos_profiles`` (YAML text or an already-parsed list).

    ``where`` names the topic and file for error messages. An empty value gives
    an empty list (the bag recorded no publisher's QoS).
    """
    if source is None or source in ("", []):
        return []
    if isinstance(source, str):
        try:
            source = yaml.safe_load(source)
        except yaml.YAMLError as error:
            raise QosError(f"{where}: offered_qos_profiles is not YAML: {error}") from None
        if not source:
            return []
    if not isinstance(source, Sequence) or isinstance(source, str):
        raise QosError(
            f"{where}: offered_qos_profiles is {type(source).__name__}, expected a list"
        )
    profiles = []
    for item in source:
        if not isinstance(item, Mapping):
            raise QosError(f"{where}: an offered QoS profile is {item!r}, expected a mapping")
        profiles.append(
            QosSpec(
                history=_policy(item.get("history", 1), _HISTORY, "history", where),
                depth=int(item.get("depth", 10)),
                reliability=_policy(
                    item.get("reliability", 1), _RELIABILITY, "reliability", where
                ),
                durability=_policy(item.get("durability", 2), _DURABILITY, "durability", where),
                liveliness=_policy(item.get("liveliness", 1), _LIVELINESS, "liveliness", where),
                deadline_ns=_duration_ns(item.get("deadline"), "deadline", where),
                lifespan_ns=_duration_ns(item.get("lifespan"), "lifespan", where),
                liveliness_lease_ns=_duration_ns(
                    item.get("liveliness_lease_duration"), "liveliness_lease_duration", where
                ),
            )
        )
    return profiles


#: Depth to publish with when the recording does not know it.
DEFAULT_DEPTH = 10


def _known_history(profile: QosSpec) -> QosSpec:
    """Return ``profile`` with a usable history and depth.

    DDS discovery does not carry the history or the depth, so a recorder that took
    the QoS from discovered publishers (ours, rosbag2's) stores ``unknown`` and 0;
    those become keep_last with the default depth.
    """
    if profile.history == "keep_all" or (profile.depth > 0 and profile.history == "keep_last"):
        return profile
    return replace(profile, history="keep_last", depth=profile.depth or DEFAULT_DEPTH)


def playback_qos(offered: Sequence[QosSpec]) -> QosSpec:
    """The profile to publish a recorded topic with.

    One recorded publisher (or several that agree): its profile, so that a
    transient-local topic is transient-local again on playback. Publishers that
    disagreed: the offer every subscriber accepts (reliable if any was reliable,
    transient-local if any was), with the largest depth. Nothing recorded: the
    ROS default (reliable, volatile, keep_last 10). An unknown history or a depth
    of 0 becomes keep_last with depth 10.
    """
    if not offered:
        return QosSpec()
    offered = [_known_history(profile) for profile in offered]
    if all(profile == offered[0] for profile in offered):
        return offered[0]
    reliable = any(p.reliability == "reliable" for p in offered)
    transient = any(p.durability == "transient_local" for p in offered)
    return QosSpec(
        history="keep_last",
        depth=max(p.depth for p in offered),
        reliability="reliable" if reliable else "best_effort",
        durability="transient_local" if transient else "volatile",
    )


def subscription_qos(offered: Sequence[QosSpec]) -> QosSpec:
    """The profile to subscribe with so that every publisher in ``offered`` matches.

    As ``ros2 topic echo`` does: reliable only if every publisher is reliable,
    transient-local only if every publisher is; otherwise best effort, volatile.
    No publisher known yet: best effort and volatile, which match anything.
    """
    reliable = bool(offered) and all(p.reliability == "reliable" for p in offered)
    transient = bool(offered) and all(p.durability == "transient_local" for p in offered)
    return QosSpec(
        history="keep_last",
        depth=max([DEFAULT_DEPTH, *(p.depth for p in offered)]),
        reliability="reliable" if reliable else "best_effort",
        durability="transient_local" if transient else "volatile",
    )
