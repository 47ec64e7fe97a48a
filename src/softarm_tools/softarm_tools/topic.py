"""``softarm topic list | echo | hz``: what a running stack is publishing.

The thin ROS side: discovery through the node's graph queries, the type and a
compatible QoS from the publishers found (``qos.subscription_qos``), printing
through ``yamlfmt`` and ``rate``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any, TextIO

from softarm_common.errors import SoftarmError
from softarm_common.msgtypes import message_class
from softarm_common.qos import parse_offered_qos, subscription_qos
from softarm_common.ros.command import CommandNode
from softarm_common.ros.qos import offered_qos, to_rclpy
from softarm_tools.graph import settled
from softarm_tools.rate import RateWindow
from softarm_tools.yamlfmt import message_to_yaml

#: With the type given, how long to look for publishers (to match their QoS).
_TYPED_WAIT_S = 0.5


class TopicError(SoftarmError):
    """A topic cannot be echoed or measured (no publisher, ambiguous type)."""


def list_topics(ros: CommandNode, spin_time_s: float, out: TextIO = sys.stdout) -> int:
    """Print every discovered topic with its types.

    The graph is watched until it has settled (``graph.settled``) or
    ``spin_time_s`` has passed.
    """
    seen = settled(ros, ros.node.get_topic_names_and_types, spin_time_s)
    for name, types in sorted(seen):
        print(f"{name} [{', '.join(types)}]", file=out)
    return 0


def resolve_topic(ros: CommandNode, topic: str) -> str:
    """``topic`` resolved to its full name, or a ``TopicError`` saying why it is no name."""
    try:
        return ros.node.resolve_topic_name(topic)
    except RuntimeError as error:  # rclpy's RCLError
        reason = str(error).removeprefix("failed to resolve name: ").split(", at ")[0]
        raise TopicError(f"{topic!r} is not a valid ROS topic name: {reason}") from None


def _discover(
    ros: CommandNode, topic: str, type_name: str | None, timeout_s: float
) -> tuple[str, Any]:
    """The topic's type and a QoS every current publisher matches.

    Without ``type_name`` this waits up to ``timeout_s`` for a publisher to
    learn the type from; with it, only a moment for discovery, and with no
    publisher yet it subscribes best effort and volatile, which match any.
    """
    node = ros.node
    wait_s = min(timeout_s, _TYPED_WAIT_S) if type_name else timeout_s
    deadline = time.monotonic() + wait_s
    infos = node.get_publishers_info_by_topic(topic)
    while not infos and time.monotonic() < deadline and not ros.stop.is_set():
        ros.spin(0.05)
        infos = node.get_publishers_info_by_topic(topic)
    if not infos and type_name is None:
        raise TopicError(
            f"topic {topic}: no publisher found in {timeout_s:g} s; give its type "
            "(e.g. 'softarm topic echo TOPIC std_msgs/msg/String') to wait for one"
        )
    types = sorted({info.topic_type for info in infos})
    if type_name is None:
        if len(types) > 1:
            raise TopicError(f"topic {topic} has publishers of several types: {', '.join(types)}")
        type_name = types[0]
    offered = parse_offered_qos([offered_qos(i.qos_profile) for i in infos], f"topic {topic}")
    return type_name, to_rclpy(subscription_qos(offered))


def _subscribe(
    ros: CommandNode,
    topic: str,
    type_name: str | None,
    timeout_s: float,
    callback: Callable[[Any], None],
    *,
    raw: bool = False,
) -> None:
    """Subscribe ``callback`` to ``topic`` with its type and a QoS its publishers match."""
    topic = resolve_topic(ros, topic)
    type_name, qos = _discover(ros, topic, type_name, timeout_s)
    cls = message_class(type_name, topic=topic)
    ros.node.create_subscription(cls, topic, callback, qos, raw=raw)


def echo(
    ros: CommandNode,
    topic: str,
    type_name: str | None,
    *,
    count: int | None,
    timeout_s: float,
    out: TextIO = sys.stdout,
) -> int:
    """Print each message on ``topic`` as YAML (``---`` between), ``count`` of them or forever."""
    printed = 0

    def on_message(message: Any) -> None:
        nonlocal printed
        if count is not None and printed >= count:
            return
        out.write(message_to_yaml(message) + "---\n")
        out.flush()
        printed += 1

    _subscribe(ros, topic, type_name, timeout_s, on_message)
    while not ros.stop.is_set() and (count is None or printed < count):
        ros.spin(0.1)
    return 0


def hz(
    ros: CommandNode,
    topic: str,
    type_name: str | None,
    *,
    window: int,
    reports: int | None,
    timeout_s: float,
    out: TextIO = sys.stdout,
) -> int:
    """Print the rate of ``topic`` once a second (``reports`` times or forever)."""
    rates = RateWindow(window)
    _subscribe(
        ros, topic, type_name, timeout_s, lambda _raw: rates.add(time.monotonic()), raw=True
    )
    printed = 0
    next_report = time.monotonic() + 1.0
    while not ros.stop.is_set() and (reports is None or printed < reports):
        ros.spin(max(0.0, next_report - time.monotonic()))
        if time.monotonic() < next_report:
            continue
        next_report += 1.0
        stats = rates.stats()
        print(stats.format() if stats else "no new messages", file=out, flush=True)
        if stats:
            printed += 1
    return 0
