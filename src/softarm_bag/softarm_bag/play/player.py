"""``softarm bag play``: publish a bag's messages, as recorded, at the recorded timing.

The thin ROS side of playback: the plan (topics, remaps, QoS) comes from
``plan``, the timing from ``schedule``, the bag's contents from ``baginfo``.
Messages are published as the raw CDR bytes stored in the bag, never decoded
and re-serialized, so a subscriber gets exactly what the recorder received.

The inner loop is lean because at high rates it is the whole cost of playback: the
bag's records go straight from ``McapScan`` to each publisher's ``publish_raw`` (its
handle held for the whole playback, as ``Publisher.publish`` would take it per
message), and the clock is read only for a message past the bag time it last
found due, so a run of messages already due is published back to back. The stop
flag and the ``/clock`` ticker are still looked at every ``_CHECK_EVERY`` messages.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from rosgraph_msgs.msg import Clock

from softarm_bag.info import read_info
from softarm_bag.mcapscan import BagError, McapScan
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
from softarm_bag.reader import bag_files, check_scan
from softarm_common.msgtypes import message_class
from softarm_common.ros import to_stamp, wait_delivered
from softarm_common.ros.command import CommandNode
from softarm_common.ros.gate import SubscriberGate
from softarm_common.ros.qos import to_rclpy

#: Longest sleep between looks at the stop flag and the keyboard.
_POLL_S = 0.1
#: How long to wait, at the end, for reliable subscribers to acknowledge.
_ACK_TIMEOUT_S = 2.0
#: Messages published back to back before the stop flag and the ticker are looked at again.
_CHECK_EVERY = 256

#: Publishes one message's raw CDR bytes (a publisher handle's ``publish_raw``).
Send = Callable[[bytes], None]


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


class _Senders(dict):
    """Channel id of one file -> ``Send`` of its topic, resolved on the channel's first message.

    A plain dict after that first lookup, so the inner loop pays one dict lookup a message.
    """

    def __init__(self, scan: McapScan, by_topic: Mapping[str, Send]) -> None:
        super().__init__()
        self._scan = scan
        self._by_topic = by_topic

    def __missing__(self, channel_id: int) -> Send:
        channel = self._scan.channels.get(channel_id)
        if channel is None:
            raise BagError(
                f"{self._scan.path}: a message on channel {channel_id}, which has no record"
            )
        send = self[channel_id] = self._by_topic[channel.topic]
        return send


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
        with Keyboard() as keyboard, ExitStack() as held:
            senders: dict[str, Send] = {}
            for topic, publisher in self._publishers.items():
                held.enter_context(publisher.handle)  # what publish() takes per message
                senders[topic] = publisher.handle.publish_raw
            if keyboard.enabled:
                self._say("Press space to pause or resume, Ctrl-C to stop.")
            clock = PlaybackClock(rate, start_ns, time.monotonic())
            if options.clock_hz is not None:
                self._ticker = Ticker(options.clock_hz, time.monotonic())
            while self._play_pass(clock, keyboard, senders, start_ns):
                if not options.loop:
                    break
                clock.restart(start_ns, time.monotonic())
        self._finish()
        stopped = " (stopped)" if self._ros.stop.is_set() else ""
        self._say(f"Played {self.published} messages in {time.monotonic() - began:.3f} s{stopped}")
        return 0

    def _play_pass(
        self, clock: PlaybackClock, keyboard: Keyboard, senders: Mapping[str, Send], start_ns: int
    ) -> bool:
        """Publish one pass over the bag; False if stopped before its end.

        In recording order (the order of the files, as ``ros2 bag play`` reads them); a
        file found truncated or damaged raises ``BagError`` naming it.
        """
        last_ns = start_ns
        due_ns = start_ns - 1  # every message stamped up to this bag time is due
        sent, check_at = 0, 0
        try:
            for path in bag_files(self._options.bag):
                scan = McapScan(path, topics=frozenset(senders))
                send = _Senders(scan, senders)
                for channel_id, _sequence, stamp, _published, raw in scan.messages():
                    if stamp < start_ns:
                        continue
                    if stamp > due_ns or sent >= check_at:
                        due_ns = self._wait(clock, keyboard, stamp)
                        if due_ns is None:
                            return False
                        check_at = sent + _CHECK_EVERY
                    send[channel_id](raw)
                    sent += 1
                    last_ns = stamp
                check_scan(scan, strict=True)
        finally:
            self.published += sent
        self._publish_clock(last_ns)
        return True

    def _wait(self, clock: PlaybackClock, keyboard: Keyboard, stamp: int) -> int | None:
        """Wait until the message stamped ``stamp`` is due; None if stopped meanwhile.

        Returns the bag time it is then (at least ``stamp``): the messages stamped up to
        it are due as well, so the caller publishes them without reading the clock.
        """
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
                    return max(stamp, clock.bag_time(now))
            if ticker is not None:
                wake = min(wake, ticker.next_s)
            for key in keyboard.wait(min(wake - now, _POLL_S)):
                if key == " ":
                    paused = clock.toggle(time.monotonic())
                    self._say("[PAUSED]" if paused else "[RUNNING]")
        return None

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
        publishers = [*self._publishers.values(), self._clock_pub]
        wait_delivered([p for p in publishers if p is not None], _ACK_TIMEOUT_S)


def play(options: PlayOptions, ros_args: list[str]) -> int:
    """Run ``softarm bag play`` with ``options``; return the exit code."""
    with CommandNode("softarm_player", ros_args) as ros:
        return Player(ros, options).run()
