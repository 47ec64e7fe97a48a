"""``recorder``: record topics into a crash-safe rosbag2 MCAP bag.

Subscribes raw to the chosen topics (or to every topic of a known type, found
again every ``discovery_period_s``), with each topic's publishers' QoS recorded.
Every ``take_period_s`` a wall-clock timer takes all the messages waiting on the
subscriptions and queues the bytes as they came, in the order they arrived, with
their receive time and the publisher's source time. The receive time is the
middleware's stamp; under ``use_sim_time``, the time of the last ``/clock`` received
before the message (what the node clock read then). With ``take_period_s`` 0 each
message is taken as it arrives, stamped with the node clock. A writer thread writes
them (``softarm_bag.recording``). SIGINT or SIGTERM: every
received message is written and the bag is finished. The arm's record (``arm``:
an arm description, or the record bringup passes for a simulated arm) goes into
``custom_data`` as ``softarm_arm_config``, so a dataset made from the bag knows
which arm it describes.
"""

from __future__ import annotations

import dataclasses
import json
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from rclpy.callback_groups import CallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock as ClockMsg

from softarm_bag import (
    ARM_CONFIG_KEY,
    RECORDING_END_KEY,
    BagError,
    BagWriter,
    TopicInfo,
    message_definition,
)
from softarm_bag.disk import DiskReport, DiskWatch
from softarm_bag.recording import ArrivalOrder, Recording, Taken, default_bag_name
from softarm_common.arm import arm_label, load_arm
from softarm_common.cdr import CdrError, time_of
from softarm_common.cli import EXIT_ERROR
from softarm_common.errors import ConfigError, SoftarmError
from softarm_common.msgtypes import MessageTypeError, message_class
from softarm_common.qos import parse_offered_qos, subscription_qos
from softarm_common.ros import Diagnostics, declare, run_node
from softarm_common.ros.diagnostics import ERROR, OK, WARN
from softarm_common.ros.qos import offered_qos, to_rclpy

#: The ``/clock`` messages' place in a take (a topic name no recorded topic has).
_CLOCK = "\0clock"


class TakenByTimer(CallbackGroup):
    """The group of subscriptions the executor never waits on: a timer takes them.

    The executor wakes, builds its wait set in Python and runs one callback per ready
    entity; at hundreds of messages a second that wake, not the bag, is the
    recorder's cost. Its subscriptions in this group stay out of the wait set.
    """

    def can_execute(self, entity: object) -> bool:
        """Never: the take timer takes this group's messages."""
        return False

    def beginning_execution(self, entity: object) -> bool:
        """Never: the take timer takes this group's messages."""
        return False


class Recorder(Node):
    """Records topics into ``output_dir/name``: ``start()`` opens the bag, ``close()`` ends it."""

    #: Not ``events``: its callbacks take the message info (sequence numbers, stamps).
    executors = ("single", "multi")

    def __init__(self) -> None:
        super().__init__("recorder")
        output_dir = declare(self, "output_dir", "bags", "directory the bag directory goes into")
        name = declare(
            self,
            "name",
            "",
            "bag name (directory); empty: softarm_<UTC time>, with _2, _3... if taken",
        )
        topics = declare(
            self,
            "topics",
            Parameter.Type.STRING_ARRAY,
            "topics to record (relative names resolve in the node's namespace); unset or "
            "empty: every topic of a known type",
        )
        exclude = declare(
            self, "exclude", Parameter.Type.STRING_ARRAY, "topics never recorded (e.g. /clock)"
        )
        self._discovery_s = declare(
            self,
            "discovery_period_s",
            1.0,
            "how often to look for new topics, s",
            lo=0.05,
            hi=60.0,
        )
        split_mb = declare(
            self,
            "split_size_mb",
            0.0,
            "start a new file at this size, MB (0: never)",
            lo=0.0,
            hi=1e6,
        )
        split_s = declare(
            self,
            "split_duration_s",
            0.0,
            "start a new file after this much log time, s (0: never)",
            lo=0.0,
            hi=1e9,
        )
        flush_s = declare(
            self,
            "chunk_flush_s",
            1.0,
            "close the open chunk and fsync this often, s: a crash loses at most this much",
            lo=0.01,
            hi=3600.0,
        )
        self._depth = declare(
            self,
            "queue_depth",
            1000,
            "subscription history depth (deep, so a burst is not dropped)",
            lo=1,
            hi=1_000_000,
        )
        compression = declare(
            self, "compression", "none", "chunk compression", choices=("none", "zstd")
        )
        arm = declare(
            self,
            "arm",
            "",
            "the arm recorded into the bag: an arm description YAML or an arm record "
            "(JSON; bringup passes its top-level arm); '' = the packaged arm.yaml; "
            "'none' = record none",
        )
        diag_s = declare(
            self, "diagnostics_period_s", 1.0, "period of /diagnostics, s", lo=0.1, hi=60.0
        )
        take_s = declare(
            self,
            "take_period_s",
            0.02,
            "take the waiting messages this often (wall clock), s, each stamped with its "
            "receive time (under use_sim_time: the last /clock received before it); "
            "0: each as it arrives, stamped with the node clock",
            lo=0.0,
            hi=1.0,
        )
        min_free_mb = declare(
            self,
            "min_free_mb",
            200.0,
            "free space below this on the bag's disk: finish the bag (complete) and exit "
            "with an error, before the disk fills; refused at start; 0: never, MB "
            "(settable while recording)",
            lo=0.0,
            hi=1e9,
            read_only=False,
        )
        disk_warn_s = declare(
            self,
            "disk_warn_s",
            1800.0,
            "warn while the disk would reach min_free_mb within this time at the rate of "
            "the last minute, s (0: never; settable while recording)",
            lo=0.0,
            hi=1e6,
            read_only=False,
        )
        self._topics = {self.resolve_topic_name(t) for t in (topics or []) if t}
        self._exclude = {self.resolve_topic_name(t) for t in (exclude or []) if t}
        self._custom: dict[str, str] = {}
        self.arm_label = "none"
        if arm != "none":
            record = load_arm(arm)
            self._custom[ARM_CONFIG_KEY] = json.dumps(record, sort_keys=True)
            self.arm_label = arm_label(record)
        self._output_dir = Path(output_dir)
        self._name = name
        self._split_size_bytes = int(split_mb * 1_000_000)
        self._split_duration_ns = int(split_s * 1e9)
        self._compression = compression
        self._flush_s = flush_s
        self._diagnostics_period_s = diag_s
        self.take_period_s = take_s
        self._disk = DiskWatch(self._output_dir, int(min_free_mb * 1_000_000), disk_warn_s)

    def start(self) -> None:
        """Open the bag, subscribe and start the timers (``run_node``, parameters passed)."""
        try:
            disk = self._check_disk()
        except OSError as error:
            raise ConfigError(
                f"cannot read the free space of {self._output_dir}: {error}"
            ) from error
        if disk.status == "full":
            raise ConfigError(
                f"{disk.line()}: free space or choose another output_dir (or lower min_free_mb)"
            )
        self.path = self._output_dir / (self._name or default_bag_name(self._output_dir))
        try:
            writer = BagWriter(
                self.path,
                split_size_bytes=self._split_size_bytes,
                split_duration_ns=self._split_duration_ns,
                compression=self._compression,
                custom_data=self._custom,
            )
        except BagError as error:
            raise ConfigError(str(error)) from error
        self.recording = Recording(writer, self._flush_s)
        self._recorded: dict[str, Subscription] = {}
        self._skipped: set[str] = set()
        self._publisher_counts: dict[str, int] = {}
        self._diagnostics = Diagnostics(self)
        self._failed = False
        self._disk_full = False
        #: Why this node ended the bag itself, kept in its custom_data ("": it was stopped).
        self._end_reason = ""
        self.exit_code = 0
        take_s = self.take_period_s
        self._by_timer = TakenByTimer() if take_s else None
        self._arrivals = ArrivalOrder()
        #: Under use_sim_time, /clock taken with the messages: their log times come from it.
        self._clock_subscription: Subscription | None = None
        self._sim_now_ns = 0
        self._bad_clocks = 0
        if take_s and self.get_parameter("use_sim_time").value:
            self._clock_subscription = self.create_subscription(
                ClockMsg,
                "/clock",
                lambda _data: None,  # never run: the take timer takes it
                # Best effort matches any /clock publisher, reliable or not.
                QoSProfile(depth=self._depth, reliability=ReliabilityPolicy.BEST_EFFORT),
                raw=True,
                callback_group=self._by_timer,
            )
        self._discover()
        # Housekeeping runs on the wall clock: under use_sim_time a lock-step clock holds
        # still until the first command, which may wait for this recorder to subscribe.
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        if self.take_period_s:
            self.create_timer(self.take_period_s, self._take_batch, clock=wall)
        self.create_timer(self._discovery_s, self._discover, clock=wall)
        self.create_timer(self._diagnostics_period_s, self._publish_diagnostics, clock=wall)
        self.get_logger().info(
            f"recording into {self.path}: "
            + (", ".join(sorted(self._topics)) if self._topics else "every topic of known type")
            + f"; arm {self.arm_label}; "
            + (
                f"taking messages every {self.take_period_s * 1e3:g} ms"
                if self.take_period_s
                else "taking each message as it arrives"
            )
        )

    @property
    def finished(self) -> bool:
        """True once the writer failed: the node stops and says why."""
        return self._failed

    def _discover(self) -> None:
        for topic, subscription in self._recorded.items():
            self._publisher_counts[topic] = subscription.get_publisher_count()
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded or topic in self._skipped or topic in self._exclude:
                continue
            if self._topics and topic not in self._topics:
                continue
            self._subscribe(topic, types)

    def _subscribe(self, topic: str, types: list[str]) -> None:
        publishers = self.get_publishers_info_by_topic(topic)
        if not publishers:
            return  # only subscribers so far: wait for a publisher and its QoS
        if len(types) != 1:
            self._skip(topic, f"it has several types {types}")
            return
        msgtype = types[0]
        try:
            cls = message_class(msgtype, topic=topic)
        except MessageTypeError as error:
            self._skip(topic, str(error))
            return
        try:
            message_definition(msgtype)
        except BagError as error:
            self._skip(topic, str(error))
            return
        offered = [offered_qos(p.qos_profile) for p in publishers]
        # What `softarm topic echo` subscribes with, but with the recorder's deep queue.
        matching = subscription_qos(parse_offered_qos(offered, topic))
        qos = to_rclpy(dataclasses.replace(matching, depth=self._depth))
        self.recording.add_topic(TopicInfo(topic, msgtype, offered))
        self._publisher_counts[topic] = len(publishers)
        self._recorded[topic] = self.create_subscription(
            cls, topic, self._callback(topic), qos, raw=True, callback_group=self._by_timer
        )
        self.get_logger().info(f"recording {topic} ({msgtype}, {len(publishers)} publishers)")

    def _skip(self, topic: str, why: str) -> None:
        self._skipped.add(topic)
        self.get_logger().warning(f"not recording {topic}: {why}")

    def _push(self, topic: str, data: bytes, info: dict[str, int], log_time_ns: int) -> None:
        """Hand one received message of ``topic`` (raw bytes, info) to the bag."""
        self.recording.push(
            topic,
            data,
            log_time_ns,
            int(info["source_timestamp"]),
            sequence=int(info["publication_sequence_number"]),
            publishers=self._publisher_counts.get(topic, 1),
        )

    def _callback(self, topic: str) -> Callable[[bytes, dict[str, int]], None]:
        """The subscription callback (each message as it arrives): it, then all waiting.

        The executor runs one callback per wake; each call takes every message already
        waiting before it returns, so at thousands a second the wake is paid per batch.
        """
        clock = self.get_clock()

        def on_message(data: bytes, info: dict[str, int]) -> None:
            now = clock.now().nanoseconds
            self._push(topic, data, info, now)
            for waiting, waiting_info in self._take(topic):
                self._push(topic, waiting, waiting_info, now)

        return on_message

    def _take(self, topic: str) -> list[tuple[bytes, dict[str, int]]]:
        """Every message waiting on ``topic``'s subscription, oldest first."""
        return _take_waiting(self._recorded[topic])

    def _take_batch(self, final: bool = False) -> None:
        """Queue every waiting message of every topic, in the order they arrived."""
        began = time.time_ns()  # the clock the middleware stamps receive times with
        taken: list[Taken] = []
        for topic in self._recorded:
            for data, info in self._take(topic):
                taken.append((int(info["received_timestamp"]) or began, topic, data, info))
        if self._clock_subscription is not None:
            for data, info in _take_waiting(self._clock_subscription):
                taken.append((int(info["received_timestamp"]) or began, _CLOCK, data, info))
        for received_ns, topic, data, info in self._arrivals.release(
            taken, None if final else began
        ):
            if self._clock_subscription is None:
                self._push(topic, data, info, received_ns)
            elif topic != _CLOCK:
                self._push(topic, data, info, self._sim_now_ns)
            else:
                try:
                    self._sim_now_ns = time_of(data)
                except CdrError as error:
                    self._bad_clocks += 1
                    self.get_logger().error(
                        f"/clock ignored ({self._bad_clocks} so far): {error}; the messages "
                        "after it keep the last good time",
                        throttle_duration_sec=10,
                    )

    def _check_disk(self) -> DiskReport:
        """Judge the bag's disk with the floor and the warning time as set now (settable)."""
        self._disk.min_free_bytes = int(self.get_parameter("min_free_mb").value * 1_000_000)
        self._disk.warn_s = self.get_parameter("disk_warn_s").value
        return self._disk.check(time.monotonic())

    def _publish_diagnostics(self) -> None:
        recording = self.recording
        if recording.error is not None and not self._failed:
            self._failed = True
            self.exit_code = EXIT_ERROR
            cause = recording.error.__cause__
            trace = "" if cause is None else "\n" + "".join(traceback.format_exception(cause))
            self.get_logger().error(f"recording stopped: {recording.error}{trace}")
        try:
            disk: DiskReport | None = self._check_disk()
        except OSError as error:
            disk = None
            self.get_logger().warning(
                f"cannot read the free space of {self._output_dir}: {error}",
                throttle_duration_sec=60.0,
            )
        status = None if disk is None else disk.status
        if status == "full" and not self._failed:
            self._failed = self._disk_full = True
            self.exit_code = EXIT_ERROR
            self._end_reason = f"bag finished before the disk filled: {disk.line()}"
            self.get_logger().error(
                f"finishing the bag before the disk fills: {disk.line()}; free space, then "
                "record the rest into a new bag"
            )
        elif status == "low":
            self.get_logger().warning(
                f"the disk is filling: {disk.line()}", throttle_duration_sec=60.0
            )
        values: dict[str, object] = {
            "bag": self.path,
            "files": len(recording.writer.files),
            "queued": recording.queued,
            "take period s": self.take_period_s,
            "malformed /clock": self._bad_clocks,
            "written": recording.written,
        }
        if disk is not None:
            values["disk free MB"] = round(disk.free_bytes / 1_000_000, 1)
            values["disk min free MB"] = disk.min_free_bytes / 1_000_000
            left = disk.seconds_left
            values["disk at min free in s"] = "never" if left is None else round(left)
        for topic, stats in recording.stats.items():
            values[f"{topic} messages"] = stats.messages
            values[f"{topic} lost"] = stats.losses.lost
            values[f"{topic} bytes"] = stats.bytes
        lost = sum(recording.lost.values())
        if recording.error is not None:
            level, message = ERROR, f"recording stopped: {recording.error}"
        elif self._disk_full:
            level, message = ERROR, self._end_reason
        elif status == "low":
            level, message = WARN, f"recording; the disk is filling: {disk.line()}"
        elif lost:
            level, message = WARN, f"recording; {lost} messages lost upstream"
        elif self._bad_clocks:
            level, message = WARN, f"recording; {self._bad_clocks} malformed /clock ignored"
        else:
            level, message = OK, "recording"
        self._diagnostics.publish(level, message, values)

    def _drain_subscriptions(self) -> None:
        """Take what the middleware holds for us: received, so it belongs in the bag."""
        if self.take_period_s:
            self._take_batch(final=True)
            return
        now = self.get_clock().now().nanoseconds
        for topic in self._recorded:
            for data, info in self._take(topic):
                self._push(topic, data, info, now)

    def close(self) -> None:
        """Write every received message and finish the bag."""
        self._drain_subscriptions()
        try:
            ended = {RECORDING_END_KEY: self._end_reason} if self._end_reason else None
            metadata = self.recording.close(ended)
        except SoftarmError as error:
            self.get_logger().error(f"the bag is incomplete: {error}; run bag_recover on it")
            self.exit_code = EXIT_ERROR
            return
        lost = sum(self.recording.lost.values())
        self.get_logger().info(
            f"bag {self.path} finished: {metadata.message_count} messages in "
            f"{len(metadata.files)} files, {lost} lost upstream"
        )


def _take_waiting(subscription: Subscription) -> list[tuple[bytes, dict[str, int]]]:
    """Every message (raw bytes, info) waiting on ``subscription``, oldest first."""
    taken = []
    with subscription.handle:
        while message := subscription.handle.take_message(subscription.msg_type, True):
            taken.append(message)
    return taken


def main(args: list[str] | None = None) -> int:
    """Run the recorder until SIGINT or SIGTERM."""
    return run_node(Recorder, args)
