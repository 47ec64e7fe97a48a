"""What ``bag play`` will publish: topic selection, remapping and QoS, from ``bag info``.

No rclpy in this module.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from softarm_bag.info import BagInfo
from softarm_common.errors import SoftarmError
from softarm_common.qos import QosSpec, playback_qos

#: Where ROS nodes under ``use_sim_time`` read the time.
CLOCK_TOPIC = "/clock"

#: Message types that drive actuators: never played unless asked for.
ACTUATION_TYPES = frozenset({"softarm_msgs/msg/PressureCommand"})


class PlanError(SoftarmError, ValueError):
    """A topic selection or remapping does not fit the bag."""


@dataclass(frozen=True)
class TopicPlan:
    """One recorded topic and how it is played."""

    recorded: str
    published: str
    type: str
    qos: QosSpec
    count: int


def absolute(name: str) -> str:
    """A topic name with its leading slash (recorded names are absolute)."""
    name = name.strip()
    return name if name.startswith("/") else "/" + name


def parse_remaps(remaps: Sequence[str]) -> dict[str, str]:
    """``old:=new`` pairs as a mapping of absolute topic names."""
    mapping: dict[str, str] = {}
    for remap in remaps:
        old, sep, new = remap.partition(":=")
        if not sep or not old.strip() or not new.strip():
            raise PlanError(
                f"--remap {remap!r}: expected OLD:=NEW, e.g. /tip_pose:=/replay/tip_pose"
            )
        mapping[absolute(old)] = absolute(new)
    return mapping


def make_plan(
    info: BagInfo, topics: Sequence[str] = (), remaps: Sequence[str] = ()
) -> list[TopicPlan]:
    """The topics to play (all, or those named), their output names and QoS.

    A named topic the bag does not hold, or a remap of one, is an error naming
    what the bag does hold; so is a remap that sends two topics to one name.
    """
    mapping = parse_remaps(remaps)
    recorded = info.topic_names()
    wanted = [absolute(t) for t in topics] if topics else recorded
    missing = [t for t in [*wanted, *mapping] if t not in recorded]
    if missing:
        raise PlanError(
            f"{info.path}: no topic {', '.join(missing)} in this bag; it has {', '.join(recorded)}"
        )
    plans = []
    for name in wanted:
        topic = info.topic(name)
        plans.append(
            TopicPlan(
                recorded=name,
                published=mapping.get(name, name),
                type=topic.type,
                qos=playback_qos(topic.offered_qos),
                count=topic.count,
            )
        )
    outputs = [p.published for p in plans]
    clashes = sorted({o for o in outputs if outputs.count(o) > 1})
    if clashes:
        raise PlanError(f"--remap sends several topics to {', '.join(clashes)}")
    return plans


def without_clock(plans: Sequence[TopicPlan]) -> tuple[list[TopicPlan], list[TopicPlan]]:
    """Split off what would be published on ``/clock``, for when the player publishes it."""
    kept = [p for p in plans if p.published != CLOCK_TOPIC]
    return kept, [p for p in plans if p.published == CLOCK_TOPIC]


def without_actuation(plans: Sequence[TopicPlan]) -> tuple[list[TopicPlan], list[TopicPlan]]:
    """Split off the topics whose messages would drive the valves (``ACTUATION_TYPES``)."""
    kept = [p for p in plans if p.type not in ACTUATION_TYPES]
    return kept, [p for p in plans if p.type in ACTUATION_TYPES]
