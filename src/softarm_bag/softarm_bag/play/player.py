"""``softarm bag play``: publish a bag's messages, as recorded, at the recorded timing.

The thin ROS side of playback: the plan (topics, remaps, QoS) comes from
``plan``, the timing from ``schedule``, the bag's contents from ``baginfo``.
Messages are published as the raw CDR bytes stored in the bag, never decoded
and re-serialized, so a subscriber gets exactly what the recorder received.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock

from softarm_bag import read_messages
from softarm_bag.info import read_info
from softarm_bag.play.keyboard import Keyboard
from softarm_bag.play.plan import (
    CLOCK_TOPIC,
    TopicPlan,
    make_plan,
    without_actuation,
    without_clock,
)
from softarm_bag.play.schedule import (
    PlaybackClock,
    Ticker,
    check_clock_hz,
    check_rate,
    start_time_ns,
)
from softarm_common.msgtypes import message_class
from softarm_common.ros import to_stamp
from softarm_common.ros.command import CommandNode
from softarm_common.ros.gate import SubscriberGate
from softarm_common.ros.qos import to_rclpy

#: Longest sleep between looks at the stop flag and the keyboard.
_POLL_S = 0.1
#: How long to wait, at the end, for reliable subscribers to acknowledge.
_ACK_TIMEOUT_S = 2.0


@dataclass
class PlayOptions:
    """What ``softarm bag play`` was asked to do."""

    bag: Path
    rate: float = 1.0
    clock_hz: float | None = None
    topics: list[str] = field(default_factory=list)
    remaps: list[str] = field(default_factory=list)
    start_offset_s: float = 0.0
    loop: bool = False
    delay_s: float = 0.0
    wait_for_subscribers: bool = False
    #: Play ``PressureCommand`` topics too (a replay then drives real valves).
    allow_actuation: bool = False


def recorded_messages(
    bag: Path, topics: set[str], start_ns: int
) -> Iterator[tuple[str, int, bytes]]:
    """(topic, receive time ns, raw CDR bytes) of ``topics`` from ``start_ns`` on.

    In recording order (the order of the files, as ``ros2 bag play`` reads them);
    a file found truncated raises ``BagError`` naming it.
    """
    for message in read_messages(bag, topics, strict=True):
        if message.log_time_ns >= start_ns:
            yield message.topic, message.log_time_ns, message.data


class Player:
    """Plays one bag on a CommandNode's node; ``run`` returns the exit code."""

    def __init__(self, ros: CommandNode, options: PlayOptions, out: TextIO = sys.stdout) -> None:
        self._ros = ros
        self._options = options
        self._out = out
        self.published = 0
        self._publishers: dict[str, Any] = {}
        self._clock_pub: Any = None
        self._ticker: Ticker | None = None

    def _say(self, text: str) -> None:
        print(text, file=self._out, flush=True)

    def run(self) -> int:
        """Play the bag (every pass, with ``loop``) until it ends or is stopped."""
        options = self._options
        node = self._ros.node
        rate = check_rate(options.rate)
        if options.clock_hz is not None:
            check_clock_hz(options.clock_hz)
        info = read_info(options.bag)
        plans = make_plan(info, options.topics, options.remaps)
        replaced: list[TopicPlan] = []
        if options.clock_hz is not None:
            plans, replaced = without_clock(plans)
        held: list[TopicPlan] = []
        if not options.allow_actuation:
            plans, held = without_actuation(plans)
        classes = {p.recorded: message_class(p.type, topic=p.recorded) for p in plans}
        start_ns = start_time_ns(info.start_ns, info.end_ns, options.start_offset_s)
        self._publishers = {
            p.recorded: node.create_publisher(classes[p.recorded], p.published, to_rclpy(p.qos))
            for p in plans
        }
        if options.clock_hz is not None:
            self._clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, 10)
        count = sum(p.count for p in plans)
        self._say(
            f"Playing {options.bag}: {len(plans)} topics, {count} messages, "
            f"from {options.start_offset_s:g} s at rate {rate:g}"
            + (f", /clock at {options.clock_hz:g} Hz" if options.clock_hz is not None else "")
        )
        for plan in replaced:
            self._say(f"  {plan.recorded} is not played: --clock publishes {CLOCK_TOPIC}")
        for plan in held:
            self._say(
                f"  {plan.recorded} [{plan.type}] is not played: it drives the valves; "
                "add --allow-actuation to play it"
            )
        for plan in plans:
            arrow = f" -> {plan.published}" if plan.published != plan.recorded else ""
            self._say(f"  {plan.recorded}{arrow} [{plan.type}] {plan.qos.describe()}")
        if options.wait_for_subscribers and not self._wait_for_subscribers():
            return 0
        if options.delay_s > 0:
            self._ros.stop.wait(options.delay_s)
        began = time.monotonic()
        with Keyboard() as keyboard:
            if keyboard.enabled:
                self._say("Press space to pause or resume, Ctrl-C to stop.")
            clock = PlaybackClock(rate, start_ns, time.monotonic())
            if options.clock_hz is not None:
                self._ticker = Ticker(options.clock_hz, time.monotonic())
            while self._play_pass(clock, keyboard, set(self._publishers), start_ns):
                if not options.loop:
                    break
                clock.restart(start_ns, time.monotonic())
        self._finish()
        stopped = " (stopped)" if self._ros.stop.is_set() else ""
        self._say(f"Played {self.published} messages in {time.monotonic() - began:.3f} s{stopped}")
        return 0

    def _play_pass(
        self, clock: PlaybackClock, keyboard: Keyboard, topics: set[str], start_ns: int
    ) -> bool:
        """Publish one pass over the bag; False if stopped before its end."""
        last_ns = start_ns
        with closing(recorded_messages(self._options.bag, topics, start_ns)) as messages:
            for topic, stamp, raw in messages:
                if not self._wait(clock, keyboard, stamp):
                    return False
                self._publishers[topic].publish(raw)
                self.published += 1
                last_ns = stamp
        self._publish_clock(last_ns)
        return True

    def _wait(self, clock: PlaybackClock, keyboard: Keyboard, stamp: int) -> bool:
        """Wait until the message stamped ``stamp`` is due; False if stopped meanwhile."""
        stop = self._ros.stop
        ticker = self._ticker
        while not stop.is_set():
            now = time.monotonic()
            if ticker is not None and ticker.due(now):
                self._publish_clock(clock.bag_time(now))
            if clock.paused:
                wake = now + _POLL_S
            else:
                wake = clock.deadline(stamp)
                if now >= wake:
                    return True
            if ticker is not None:
                wake = min(wake, ticker.next_s)
            for key in keyboard.wait(min(wake - now, _POLL_S)):
                if key == " ":
                    paused = clock.toggle(time.monotonic())
                    self._say("[PAUSED]" if paused else "[RUNNING]")
        return False

    def _publish_clock(self, bag_ns: int) -> None:
        if self._clock_pub is not None:
            self._clock_pub.publish(Clock(clock=to_stamp(bag_ns)))

    def _wait_for_subscribers(self) -> bool:
        """Wait until every topic (and ``/clock``, with ``--clock``) has a subscriber.

        Through ``SubscriberGate``: the count, then discovery settling, so the first
        messages are not sent before the subscriber's side has matched. False if
        stopped first.
        """
        publishers = [*self._publishers.values()]
        if self._clock_pub is not None:
            publishers.append(self._clock_pub)
        gate = SubscriberGate(self._ros.node, {p.topic_name: 1 for p in publishers})
        if gate.missing():
            self._say(f"Waiting for subscribers on {', '.join(gate.missing())}")
        while not self._ros.stop.is_set():
            if gate.check():
                return True
            self._ros.stop.wait(0.02)
        return False

    def _finish(self) -> None:
        """Give reliable subscribers a moment to acknowledge the last messages."""
        deadline = time.monotonic() + _ACK_TIMEOUT_S
        for publisher in [*self._publishers.values(), self._clock_pub]:
            left = deadline - time.monotonic()
            if publisher is not None and left > 0:
                publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))


def play(options: PlayOptions, ros_args: list[str]) -> int:
    """Run ``softarm bag play`` with ``options``; return the exit code."""
    with CommandNode("softarm_player", ros_args) as ros:
        return Player(ros, options).run()
