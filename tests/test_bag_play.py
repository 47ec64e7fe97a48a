"""softarm bag play: raw bytes as recorded, recorded timing and QoS, rate, /clock, selection.

Every test plays a bag with known content through the installed ``softarm``
command in its own process and checks what arrives over DDS in the probe.
"""

from __future__ import annotations

import contextlib
import io
import os
import pty
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
from mcap.writer import Writer as McapWriter
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from bagmaker import mcap_file, periodic, qos, string_cdr, write_bag
from bagrecord import publish_streams, record
from harness import MessageQueue, Probe, executable, wait_until
from softarm_bag import BagMetadata, RawMessage, read_messages
from softarm_bag.play.player import Player, PlayOptions
from softarm_common.ros.command import CommandNode
from softarm_msgs.msg import PressureCommand
from softarm_tools.cli import main

S = 1_000_000_000
RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def softarm(*args: str) -> list[str]:
    return [str(executable("softarm_tools", "softarm")), *args]


def arrivals(
    probe: Probe, msg_type: type, topic: str, qos_profile: QoSProfile = RELIABLE
) -> MessageQueue:
    """Raw messages on ``topic`` as (monotonic receive time, bytes)."""
    queue = MessageQueue()
    probe.node.create_subscription(
        msg_type, topic, lambda raw: queue._push((time.monotonic(), raw)), qos_profile, raw=True
    )
    return queue


def within(errors: list[float], tolerance_s: float) -> float:
    """The fraction of ``errors`` no larger than ``tolerance_s``."""
    return sum(abs(e) <= tolerance_s for e in errors) / len(errors)


def timing_errors(
    received: list[tuple[float, bytes]], recorded: list[tuple[int, bytes]], rate: float = 1.0
) -> list[float]:
    """How late each message arrived relative to the first, against the bag's spacing / rate."""
    t0, b0 = received[0][0], recorded[0][0]
    return [
        (t - t0) - (b - b0) / S / rate for (t, _), (b, _) in zip(received, recorded, strict=True)
    ]


def command(i: int) -> PressureCommand:
    message = PressureCommand(pressure_kpa=[1.5 * i] * 6)
    message.header.stamp.sec = i
    message.header.frame_id = "softarm_base"
    return message


def offsets(messages: list[RawMessage], topic: str, *, published: bool = False) -> list[float]:
    """Seconds from the bag's first message to each message on ``topic``.

    ``published``: by publish (source) time, when the player sent it, rather than by
    when the recorder got it, so a stall of the second recorder does not count.
    """
    t0 = messages[0].publish_time_ns if published else messages[0].log_time_ns
    return [
        ((m.publish_time_ns if published else m.log_time_ns) - t0) / S
        for m in messages
        if m.topic == topic
    ]


def test_a_recorded_bag_played_and_recorded_again_has_the_same_bytes_and_timing(
    tmp_path: Path, launch, probe: Probe
) -> None:
    streams = {
        "/softarm/pressure_command": (
            PressureCommand,
            [(i * 0.05, command(i)) for i in range(20)],
        ),
        "/chatter": (String, [(i * 0.02, String(data=f"chatter #{i}")) for i in range(50)]),
    }
    topics = list(streams)
    first = record(
        launch,
        tmp_path,
        "first",
        topics,
        lambda rec: publish_streams(probe, rec, streams, RELIABLE),
    )

    # The probe's publishers leave the graph, so that what the second recording saw
    # offered on these topics is the player's QoS alone, not also theirs.
    for publisher in list(probe.node.publishers):
        if publisher.topic_name in topics:
            probe.node.destroy_publisher(publisher)

    def replay(_recorder) -> None:
        # No valve listens here: the bag's pressure commands may be played.
        player = launch.command(
            softarm("bag", "play", str(first), "--wait-for-subscribers", "--allow-actuation")
        )
        assert player.wait(30) == 0
        assert "Played 70 messages" in player.log()

    second = record(launch, tmp_path, "second", topics, replay)
    recorded, replayed = list(read_messages(first)), list(read_messages(second))
    assert len(recorded) == 70
    sent_errors, received_errors = [], []
    for topic in topics:
        assert [m.data for m in replayed if m.topic == topic] == [
            m.data for m in recorded if m.topic == topic
        ]
        before = offsets(recorded, topic)
        sent = offsets(replayed, topic, published=True)
        sent_errors += [b - a for a, b in zip(before, sent, strict=True)]
        received = offsets(replayed, topic)
        received_errors += [b - a for a, b in zip(before, received, strict=True)]
    # Two shared cores: most messages are on time, a stall of a few hundred ms may happen.
    assert within(sent_errors, 0.03) >= 0.9, sent_errors
    assert max(abs(e) for e in sent_errors) < 0.5, sent_errors
    # As the second recorder received them, too, if less precisely.
    assert max(abs(e) for e in received_errors) < 1.0, received_errors
    # The recorded QoS went through playback into the second recording.
    for topic in topics:
        assert (
            BagMetadata.read(second).topics[topic].offered_qos
            == BagMetadata.read(first).topics[topic].offered_qos
        )


def test_rate_10_plays_ten_times_faster(tmp_path: Path, launch, probe: Probe) -> None:
    ticks = periodic("/tick", 20, 41)  # 2 s of bag
    bag = write_bag(tmp_path / "ticks", {"/tick": ticks})
    got = arrivals(probe, String, "/tick")
    # A lone .mcap file plays as well as its bag directory.
    player = launch.command(
        softarm("bag", "play", str(mcap_file(bag)), "--rate", "10", "--wait-for-subscribers")
    )
    got.wait_for(count=41, timeout=20)
    assert player.wait(20) == 0
    span = got.messages[-1][0] - got.messages[0][0]
    assert 0.15 < span < 0.4, span  # 2.0 s at rate 1
    errors = timing_errors(got.messages, ticks, rate=10)
    assert within(errors, 0.02) >= 0.9, errors


def test_clock_from_the_bag_drives_a_node_under_use_sim_time(
    tmp_path: Path, launch, probe: Probe
) -> None:
    ticks = periodic("/tick", 10, 30, start_ns=1000 * S)  # bag time 1000.0 s to 1002.9 s
    bag = write_bag(tmp_path / "clocked", {"/tick": ticks})
    follower = Node(
        "sim_time_follower",
        context=probe.context,
        parameter_overrides=[Parameter("use_sim_time", value=True)],
    )
    probe.executor.add_node(follower)
    try:

        def sim_ns() -> int:
            return follower.get_clock().now().nanoseconds

        got = arrivals(probe, String, "/tick")
        player = launch.command(
            softarm(
                "bag", "play", str(bag), "--rate", "2", "--clock", "50", "--wait-for-subscribers"
            )
        )
        wait_until(lambda: sim_ns() >= 1000.2 * S, timeout=20, what="sim time from the bag")
        wall0, sim0 = time.monotonic(), sim_ns()
        time.sleep(0.5)
        wall1, sim1 = time.monotonic(), sim_ns()
        assert (sim1 - sim0) / S / (wall1 - wall0) == pytest.approx(2.0, abs=0.4)
        assert player.wait(20) == 0
        assert len(got.wait_for(count=30)) == 30
        # The last /clock is the bag's last message time.
        wait_until(lambda: abs(sim_ns() - ticks[-1][0]) < 0.05 * S, timeout=5, what="final clock")
    finally:
        probe.executor.remove_node(follower)
        follower.destroy_node()


def test_topic_selection_remap_start_offset_and_recorded_qos(
    tmp_path: Path, launch, probe: Probe
) -> None:
    a = periodic("/a", 20, 20)
    bag = write_bag(
        tmp_path / "two",
        {"/a": a, "/b": periodic("/b", 20, 20)},
        offered={"/a": [qos(reliable=False, transient=True, depth=5)]},
    )
    latched = QoSProfile(
        depth=5,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    remapped = arrivals(probe, String, "/replayed/a", latched)
    original = arrivals(probe, String, "/a")
    other = arrivals(probe, String, "/b")
    player = launch.command(
        softarm(
            "bag",
            "play",
            str(bag),
            "--topics",
            "/a",
            "--remap",
            "/a:=/replayed/a",
            "--start-offset",
            "0.5",
            "--wait-for-subscribers",
        )
    )
    wait_until(
        lambda: probe.node.get_publishers_info_by_topic("/replayed/a"), what="player's publisher"
    )
    (info,) = probe.node.get_publishers_info_by_topic("/replayed/a")
    assert info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert player.wait(30) == 0
    wanted = [raw for _, raw in a[10:]]
    # Best effort, as recorded: a loaded machine may drop one, so wait for the last
    # to arrive (or not) and check what came: the bag's second half, in order.
    with contextlib.suppress(TimeoutError):
        wait_until(lambda: len(remapped.messages) == len(wanted), timeout=2.0)
    received = [raw for _, raw in remapped.messages]
    assert len(received) >= len(wanted) - 2, f"{len(received)} of {len(wanted)} arrived"
    assert all(raw in wanted for raw in received), "a message from before the start offset"
    assert received == sorted(received, key=wanted.index), "out of order"
    assert original.messages == [] and other.messages == []


def test_loop_repeats_until_ctrl_c_which_stops_cleanly(
    tmp_path: Path, launch, probe: Probe
) -> None:
    short = periodic("/looped", 20, 5)
    bag = write_bag(tmp_path / "short", {"/looped": short})
    got = arrivals(probe, String, "/looped")
    player = launch.command(softarm("bag", "play", str(bag), "--loop", "--wait-for-subscribers"))
    got.wait_for(count=12, timeout=20)
    assert player.stop(signal.SIGINT, timeout=10) == 0
    assert "(stopped)" in player.log()
    received = [raw for _, raw in got.messages]
    assert received[:12] == [raw for _, raw in short] * 2 + [raw for _, raw in short[:2]]


def test_space_pauses_and_resumes_when_run_in_a_terminal(tmp_path: Path, probe: Probe) -> None:
    ticks = periodic("/paused", 20, 30)  # 1.45 s of bag
    bag = write_bag(tmp_path / "pausable", {"/paused": ticks})
    got = arrivals(probe, String, "/paused")
    master, slave = pty.openpty()
    log = tmp_path / "play.log"
    with log.open("wb") as out:
        player = subprocess.Popen(
            softarm("bag", "play", str(bag), "--wait-for-subscribers"),
            stdin=slave,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    os.close(slave)
    try:
        got.wait_for(count=5, timeout=20)
        os.write(master, b" ")
        wait_until(lambda: "[PAUSED]" in log.read_text(), timeout=5, what="pause")
        paused_count = len(got.messages)
        time.sleep(0.6)
        assert len(got.messages) <= paused_count + 1
        os.write(master, b" ")
        got.wait_for(count=30, timeout=20)
        assert player.wait(10) == 0
        text = log.read_text()
        assert "Press space to pause" in text and "[RUNNING]" in text
        assert [raw for _, raw in got.messages] == [raw for _, raw in ticks]
    finally:
        if player.poll() is None:
            player.kill()
        os.close(master)


def test_truncated_bag_and_unknown_type_are_clear_errors(tmp_path: Path, capsys) -> None:
    bag = write_bag(tmp_path / "whole", {"/x": periodic("/x", 10, 50)})
    (file,) = bag.glob("*.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(file.read_bytes()[:-200])
    assert main(["bag", "play", str(cut)]) == 2
    assert f"{cut}: truncated" in capsys.readouterr().err

    foreign = tmp_path / "foreign.mcap"
    with foreign.open("wb") as stream:
        writer = McapWriter(stream)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema("nonexistent_msgs/msg/Thing", "ros2msg", b"int32 x")
        channel = writer.register_channel("/thing", "cdr", schema, {"offered_qos_profiles": ""})
        writer.add_message(channel, log_time=S, data=string_cdr("x"), publish_time=S)
        writer.finish()
    assert main(["bag", "play", str(foreign)]) == 2
    err = capsys.readouterr().err
    assert "nonexistent_msgs/msg/Thing (topic /thing)" in err and "not installed" in err
    assert main(["bag", "play", str(bag), "--rate", "0"]) == 2
    assert "--rate 0" in capsys.readouterr().err
    assert main(["bag", "play", str(bag), "--clock", "-5"]) == 2
    assert "--clock -5" in capsys.readouterr().err


class StopAfter(threading.Event):
    """A stop flag that Ctrl-C sets between its ``checks``-th and next look."""

    def __init__(self, checks: int) -> None:
        super().__init__()
        self.looks = 0
        self._checks = checks

    def is_set(self) -> bool:
        self.looks += 1
        if self.looks > self._checks:
            self.set()
        return super().is_set()


def test_ctrl_c_stops_a_run_of_messages_that_are_all_due(tmp_path: Path) -> None:
    # At a rate this high every message is due at once and the player publishes them
    # back to back; it must still look at the stop flag now and then, not only at the
    # end of the bag. In process, so Ctrl-C lands at a known look, mid-run.
    bag = write_bag(tmp_path / "burst", {"/burst": periodic("/burst", 1000, 3000)})
    out = io.StringIO()
    with CommandNode("burst_player") as ros:
        ros.stop = StopAfter(checks=3)
        player = Player(ros, PlayOptions(bag=bag, rate=1e9), out=out)
        assert player.run() == 0
    assert 0 < player.published < 3000, player.published
    assert f"Played {player.published} messages" in out.getvalue()
    assert "(stopped)" in out.getvalue()
