"""``softarm bag play`` throughput: the highest playback rate in messages per second.

A bag of N ``softarm_msgs/PressureCommand`` messages (84 bytes of CDR each, 1 ms
apart) is played by the real ``Player`` (reading the bag, scheduling against the
monotonic clock, publishing the raw bytes) at a rate so high that every message is
already due, so the player runs as fast as it can. Baseline in the same run and
process: a bare rclpy publisher publishing the same raw bytes N times in a loop
(``publisher.publish(raw)``). The player publishes through the publisher handle's
``publish_raw`` (what ``publish`` calls, without its per-message checks), so the floor
of a loop of that call is printed too: the player's ratio to it is what reading the
bag and scheduling cost. All publish with the same QoS and no subscriber (the cost
measured is the sender's). ``PressureCommand`` is an actuation type, played only with
``allow_actuation``.

Usage: ``python bench/bench_bag_play.py [messages]`` (default 100000).
"""

from __future__ import annotations

import io
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "97")

from rclpy.serialization import serialize_message
from rosbags.rosbag2 import StoragePlugin, Writer

from softarm_bag import typestore
from softarm_bag.play.player import Player, PlayOptions
from softarm_common.ros.command import CommandNode
from softarm_msgs.msg import PressureCommand

TOPIC = "/softarm/pressure_command"
TYPE = "softarm_msgs/msg/PressureCommand"


def make_bag(path: Path, count: int) -> bytes:
    message = PressureCommand(pressure_kpa=[12.5] * 6)
    message.header.frame_id = "softarm_base"
    raw = serialize_message(message)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection(TOPIC, TYPE, typestore=typestore())
        for i in range(count):
            writer.write(connection, 1_000_000_000 + i * 1_000_000, raw)
    return raw


def main() -> int:
    count = int(sys.argv[1]) if len(sys.argv) > 1 else 100_000
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench"
        raw = make_bag(bag, count)
        with CommandNode("bench_bag_play") as ros:
            rates: dict[str, list[float]] = {"play": [], "bare": [], "floor": []}
            options = PlayOptions(bag=bag, rate=1e9, allow_actuation=True)
            for _ in range(3):
                player = Player(ros, options, out=io.StringIO())
                start = time.perf_counter()
                player.run()
                rates["play"].append(player.published / (time.perf_counter() - start))
                publisher = ros.node.create_publisher(PressureCommand, "/bench_bare", 10)
                start = time.perf_counter()
                for _ in range(count):
                    publisher.publish(raw)
                rates["bare"].append(count / (time.perf_counter() - start))
                with publisher.handle:
                    publish_raw = publisher.handle.publish_raw
                    start = time.perf_counter()
                    for _ in range(count):
                        publish_raw(raw)
                    rates["floor"].append(count / (time.perf_counter() - start))
                ros.node.destroy_publisher(publisher)
    play, bare, floor = (statistics.median(rates[k]) for k in ("play", "bare", "floor"))
    print(f"messages: {count} x {len(raw)} B, median of 3 runs")
    print(f"bag play (read + schedule + publish raw): {play:,.0f} msg/s")
    print(f"bare publisher (publish(raw) in a loop):  {bare:,.0f} msg/s")
    print(f"floor (handle.publish_raw in a loop):     {floor:,.0f} msg/s")
    print(f"ratio play / bare: {play / bare:.2f}; play / floor: {play / floor:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
