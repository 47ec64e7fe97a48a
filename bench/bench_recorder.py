"""The highest message rate the recorder sustains with zero loss, beside a null subscriber.

In the same run, on the same topics, two processes subscribe: the ``recorder`` node
(writing the bag) and the baseline, a single-threaded rclpy subscriber whose raw
callback only counts (one executor wake per message, as the recorder was before it
took each wake's whole queue). A publisher in this process sends 200-byte
PressureCommand messages (CDR, raw bytes; best effort, so a subscriber that falls
behind loses messages instead of slowing the publisher) at rising rates for
``seconds`` each, one topic per rate. A rate is sustained when a subscriber
received every message sent at it.

Usage: ``python bench/bench_recorder.py [seconds]`` (default 10).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message

from softarm_bag import read_messages
from softarm_common.launching import find_executable, node_command, write_params_file
from softarm_msgs.msg import PressureCommand

ROOT = Path(__file__).resolve().parents[1]
RATES = [2500, 5000, 7500, 10000, 15000, 20000, 25000, 30000]
#: The least CDR size of each message, bytes (a padded frame_id makes it up; with CDR's
#: 8-byte alignment of the pressures it comes to 204).
MESSAGE_BYTES = 200
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)

NULL_SUBSCRIBER = """
import json, signal, sys, rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from softarm_msgs.msg import PressureCommand
rclpy.init()
node = Node("null_subscriber")
counts = {}
def make(topic):
    counts[topic] = 0
    def cb(data, info):
        counts[topic] += 1
    return cb
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
subs = [node.create_subscription(PressureCommand, t, make(t), qos, raw=True) for t in sys.argv[1:]]
stop = []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
while not stop:
    rclpy.spin_once(node, timeout_sec=0.05)
print(json.dumps(counts), flush=True)
"""


def topic(rate: int) -> str:
    return f"/bench/rate_{rate}"


def highest(lossless: list[bool]) -> int:
    """The highest rate up to which every rate was received without loss."""
    best = 0
    for rate, ok in zip(RATES, lossless, strict=True):
        if not ok:
            break
        best = rate
    return best


def message_bytes() -> bytes:
    """A PressureCommand of at least ``MESSAGE_BYTES`` bytes of CDR."""
    message = PressureCommand(pressure_kpa=[1.0] * 6)
    while len(raw := serialize_message(message)) < MESSAGE_BYTES:
        message.header.frame_id += "x"
    return raw


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    os.environ.setdefault("ROS_DOMAIN_ID", "231")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    out = Path(tempfile.mkdtemp(prefix="bench-recorder-"))
    topics = [topic(r) for r in RATES]
    params = write_params_file(
        out.with_suffix(".params.yaml"),
        {
            "output_dir": str(out),
            "name": "bench",
            "topics": topics,
            "discovery_period_s": 0.2,
            "arm": "none",
        },
    )
    exe = find_executable("softarm_bag", "recorder", prefixes=[ROOT / "install/softarm_bag"])
    recorder = subprocess.Popen(
        node_command([exe], params_file=params),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    null = subprocess.Popen(
        [sys.executable, "-c", NULL_SUBSCRIBER, *topics], stdout=subprocess.PIPE, text=True
    )
    rclpy.init()
    node = Node("bench_publisher")
    publishers = {r: node.create_publisher(PressureCommand, topic(r), QOS) for r in RATES}
    deadline = time.monotonic() + 30
    while any(p.get_subscription_count() < 2 for p in publishers.values()):
        if time.monotonic() > deadline:
            raise SystemExit("the recorder and the null subscriber did not subscribe in 30 s")
        time.sleep(0.05)
    time.sleep(1.0)
    raw = message_bytes()
    sent: dict[int, tuple[int, float]] = {}
    for rate in RATES:
        publisher = publishers[rate]
        count, start = 0, time.perf_counter()
        total = int(rate * seconds)
        while count < total:
            due = int((time.perf_counter() - start) * rate) + 1
            while count < min(due, total):
                publisher.publish(raw)
                count += 1
            time.sleep(0.0005)
        sent[rate] = (count, count / (time.perf_counter() - start))
        time.sleep(1.0)  # let both subscribers drain before the next rate
    time.sleep(1.0)
    null.send_signal(signal.SIGINT)
    baseline = json.loads(null.communicate(timeout=30)[0])
    recorder.send_signal(signal.SIGINT)
    recorder.wait(60)
    recorded: dict[str, int] = {}
    for m in read_messages(out / "bench"):
        recorded[m.topic] = recorded.get(m.topic, 0) + 1
    node.destroy_node()
    rclpy.shutdown()

    print(f"{len(raw)}-byte messages, {seconds:g} s per rate")
    print(f"{'rate/s':>8} {'achieved':>9} {'sent':>6} {'recorder':>9} {'null sub':>9}")
    lossless: dict[str, list[bool]] = {"recorder": [], "null": []}
    for rate in RATES:
        count, achieved = sent[rate]
        got_rec = recorded.get(topic(rate), 0)
        got_null = baseline.get(topic(rate), 0)
        print(f"{rate:>8} {achieved:>9.0f} {count:>6} {got_rec:>9} {got_null:>9}")
        lossless["recorder"].append(got_rec == count)
        lossless["null"].append(got_null == count)
    best = {name: highest(ok) for name, ok in lossless.items()}
    print(f"recorder: highest zero-loss rate {best['recorder']} msg/s")
    print(f"null subscriber (baseline): highest zero-loss rate {best['null']} msg/s")
    if best["null"]:
        print(f"ratio recorder / null subscriber: {best['recorder'] / best['null']:.2f}")


if __name__ == "__main__":
    main()
