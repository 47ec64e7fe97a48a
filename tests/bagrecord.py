"""Recording known streams with our ``recorder`` node, for the bag CLI tests.

``record`` starts the installed recorder on the given topics, waits until it
subscribes, runs ``body`` (which publishes, or plays a bag), then stops the
recorder with SIGINT so the bag is finished. ``publish_streams`` publishes
messages from the probe at fixed offsets on the monotonic clock.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import QoSProfile

from harness import Launcher, Probe

#: (seconds after the start, message) of one topic.
Stream = Sequence[tuple[float, Any]]


def start_recorder(
    launch: Launcher,
    directory: Path,
    name: str,
    topics: Sequence[str],
    *,
    namespace: str | None = None,
    timeout: float = 20.0,
    **params: Any,
) -> Any:
    """The recorder writing ``directory/name`` from ``topics``, once it is up."""
    recorder = launch.node(
        "softarm_bag",
        "recorder",
        **({"namespace": namespace} if namespace else {}),
        params={
            "output_dir": str(directory),
            "name": name,
            "topics": list(topics),
            "discovery_period_s": 0.2,
            **params,
        },
    )
    recorder.wait_for_log("recording into", timeout=timeout)
    return recorder


def record(
    launch: Launcher,
    directory: Path,
    name: str,
    topics: Sequence[str],
    body: Callable[[Any], None],
) -> Path:
    """Run ``body(recorder)`` while the recorder records ``topics``; return the finished bag."""
    recorder = start_recorder(launch, directory, name, topics)
    body(recorder)
    assert recorder.stop() == 0, recorder.log()
    return directory / name


def publish_streams(
    probe: Probe, recorder: Any, streams: Mapping[str, tuple[type, Stream]], qos: QoSProfile
) -> None:
    """Publish each topic's messages at their offsets, once the recorder subscribed to all."""
    publishers = {
        topic: probe.publisher(msg_type, topic, qos) for topic, (msg_type, _) in streams.items()
    }
    for topic, publisher in publishers.items():
        recorder.wait_for_log(f"recording {topic}")
        probe.wait_for_subscribers(publisher)
    schedule = sorted(
        (
            (offset, topic, message)
            for topic, (_, items) in streams.items()
            for offset, message in items
        ),
        key=lambda item: (item[0], item[1]),
    )
    start = time.monotonic()
    for offset, topic, message in schedule:
        delay = start + offset - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        publishers[topic].publish(message)
    # Gone once delivered: a later recorder must not subscribe on them before its own
    # publishers appear (a volatile reader then skips what the new ones sent first).
    for publisher in publishers.values():
        publisher.wait_for_all_acked(Duration(seconds=10))
        probe.node.destroy_publisher(publisher)
