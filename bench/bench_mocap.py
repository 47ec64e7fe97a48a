"""Mocap benchmark: VRPN decode throughput, and server-to-tip_pose latency at 360 Hz.

1. Decode: 100k Pos_Quat reports (plus descriptions) fed to ``Decoder`` in 64 KiB
   chunks, beside a bare ``struct.unpack_from`` loop over the same bytes that
   knows the layout in advance (no framing checks, no id maps, no events).
2. Where one report's time goes in ``mocap_node``, per stage, single-threaded: decode
   (``Decoder.feed`` of one message), transform (``BodyTracker.update``: checks, world
   frame, tip in the base frame), build the ``PoseStamped``, publish it (no subscriber).
3. Latency: a ``VrpnServer`` in this process publishes a tip pose at 360 Hz to a
   real ``mocap_node`` process; an rclpy subscriber here stamps each ``tip_pose``
   on arrival. Beside it, in the same run, a bare TCP echo over loopback at the
   same rate and message size (the round trip of one VRPN message).

Run: ``source env.sh && python bench/bench_mocap.py`` (loopback only).
"""

from __future__ import annotations

import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "211")

import numpy as np

from softarm_common.launching import find_executable, node_command, write_params_file
from softarm_mocap.vrpn import VrpnServer, codec

ROOT = Path(__file__).resolve().parents[1]
N_REPORTS = 100_000
RATE_HZ = 360.0
DURATION_S = 6.0
CHUNK = 65536


def make_stream(n: int) -> bytes:
    parts = [
        codec.pack_cookie(),
        codec.pack_description(codec.TYPE_DESCRIPTION, 0, codec.POS_QUAT_TYPE),
        codec.pack_description(codec.SENDER_DESCRIPTION, 0, "arm_base"),
        codec.pack_description(codec.SENDER_DESCRIPTION, 1, "arm_tip"),
    ]
    body = codec.pack_pos_quat(0, (0.1, 0.2, 0.3), (0.0, 0.0, 0.0, 1.0))
    parts += [codec.pack_message(i % 2, 0, body, 1.7e9 + i / 720, i) for i in range(n)]
    return b"".join(parts)


def bench_decode() -> tuple[float, float]:
    stream = make_stream(N_REPORTS)
    best = 0.0
    for _ in range(3):
        decoder = codec.Decoder()
        start = time.perf_counter()
        count = 0
        for offset in range(0, len(stream), CHUNK):
            for event in decoder.feed(stream[offset : offset + CHUNK]):
                count += isinstance(event, codec.TrackerReport)
        best = max(best, count / (time.perf_counter() - start))
        assert count == N_REPORTS, count
    header = struct.Struct(">iiiiiI")
    report = struct.Struct(">ii7d")
    first = len(make_stream(0))
    size = codec.HEADER_SIZE + codec.POS_QUAT_SIZE
    baseline = 0.0
    for _ in range(3):
        start = time.perf_counter()
        count = 0
        for offset in range(first, len(stream), size):
            header.unpack_from(stream, offset)
            report.unpack_from(stream, offset + codec.HEADER_SIZE)
            count += 1
        baseline = max(baseline, count / (time.perf_counter() - start))
    return best, baseline


def bench_stages(n: int = 20_000) -> dict[str, float]:
    """Microseconds per report in each stage of mocap_node's path (see the module doc)."""
    import rclpy
    from geometry_msgs.msg import PoseStamped

    from softarm_common.ros import PoseMessage
    from softarm_mocap.bodies import BodyTracker
    from softarm_mocap.frames import Pose, WorldFrame

    stream = make_stream(n)
    head = len(make_stream(0))
    size = codec.HEADER_SIZE + codec.POS_QUAT_SIZE
    messages = [stream[i : i + size] for i in range(head, len(stream), size)]
    decoder = codec.Decoder()
    list(decoder.feed(stream[:head]))
    times: dict[str, float] = {}
    start = time.perf_counter()
    reports = [e for m in messages for e in decoder.feed(m) if isinstance(e, codec.TrackerReport)]
    times["decode"] = time.perf_counter() - start
    tracker = BodyTracker(WorldFrame(1.0, "z"), "arm_tip", "arm_base", Pose.identity(), 1.0)
    start = time.perf_counter()
    updates = [
        tracker.update(r.sender, r.sensor, r.position, r.orientation_xyzw, k * 1e-3)
        for k, r in enumerate(reports)
    ]
    times["transform"] = time.perf_counter() - start
    start = time.perf_counter()
    # One message filled in place, as mocap_node does: the list holds it once per pose.
    filler = PoseMessage("world")
    built = [filler.of(*u.world, 1_700_000_000_000_000_000) for u in updates]
    times["build message"] = time.perf_counter() - start
    rclpy.init()
    node = rclpy.create_node("bench_mocap_stages")
    publisher = node.create_publisher(PoseStamped, "/bench/stages", 10)
    start = time.perf_counter()
    for message in built:
        publisher.publish(message)
    times["publish"] = time.perf_counter() - start
    node.destroy_node()
    rclpy.try_shutdown()
    return {stage: seconds / len(reports) * 1e6 for stage, seconds in times.items()}


def pace(rate_hz: float, duration_s: float):
    """Yield (index, send time) at ``rate_hz`` for ``duration_s``."""
    period = 1.0 / rate_hz
    start = time.monotonic()
    for i in range(int(duration_s * rate_hz)):
        target = start + i * period
        delay = target - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        yield i


def bench_echo() -> np.ndarray:
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    size = codec.HEADER_SIZE + codec.POS_QUAT_SIZE

    def echo() -> None:
        conn, _ = listener.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        while data := conn.recv(4096):
            conn.sendall(data)
        conn.close()

    thread = threading.Thread(target=echo, daemon=True)
    thread.start()
    client = socket.create_connection(listener.getsockname())
    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    message = b"\1" * size
    rtts = []
    for _ in pace(RATE_HZ, DURATION_S / 2):
        sent = time.perf_counter_ns()
        client.sendall(message)
        got = 0
        while got < size:
            got += len(client.recv(4096))
        rtts.append(time.perf_counter_ns() - sent)
    client.close()
    thread.join(5)
    listener.close()
    return np.asarray(rtts) * 1e-6


def bench_latency() -> tuple[np.ndarray, int]:
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.executors import SingleThreadedExecutor

    from softarm_common.ros import POSE_QOS

    sent_ns: dict[int, int] = {}
    latencies: list[int] = []

    def on_tip(msg: PoseStamped) -> None:
        now = time.time_ns()
        index = round(msg.pose.position.x * 1e4)
        if index in sent_ns:
            latencies.append(now - sent_ns[index])

    rclpy.init()
    node = rclpy.create_node("bench_mocap_probe")
    node.create_subscription(PoseStamped, "/softarm/tip_pose", on_tip, POSE_QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    server = VrpnServer(port=0).start()
    params = write_params_file(
        tempfile.mkstemp(suffix=".yaml")[1],
        {"port": server.port, "base_body": "", "tip_body": "tip"},
    )
    exe = find_executable("softarm_mocap", "mocap_node", prefixes=[ROOT / "install/softarm_mocap"])
    process = subprocess.Popen(
        node_command([exe], namespace="/softarm", params_file=params),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        if not server.wait_for_clients(1, 30):
            sys.exit("mocap_node did not connect")
        deadline = time.monotonic() + 30
        while node.count_publishers("/softarm/tip_pose") == 0 or not latencies:
            if time.monotonic() > deadline:
                sys.exit("no tip_pose from mocap_node")
            sent_ns[-1] = time.time_ns()
            server.publish("tip", (-1e-4, 0.0, 0.3), (0.0, 0.0, 0.0, 1.0))
            time.sleep(0.05)
        latencies.clear()
        for i in pace(RATE_HZ, DURATION_S):
            sent_ns[i] = time.time_ns()
            server.publish("tip", (i * 1e-4, 0.0, 0.3), (0.0, 0.0, 0.0, 1.0))  # within reach
        time.sleep(0.5)
        sent = int(DURATION_S * RATE_HZ)
    finally:
        process.send_signal(2)
        process.wait(15)
        server.stop()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        params.unlink()
    return np.asarray(latencies) * 1e-6, sent


def main() -> None:
    decoded, baseline = bench_decode()
    print(f"decode: {decoded:,.0f} reports/s (Decoder, 64 KiB chunks)")
    print(f"        {baseline:,.0f} reports/s (bare struct.unpack_from loop, same bytes)")
    print(f"        ratio Decoder/baseline = {decoded / baseline:.2f}")
    stages = bench_stages()
    print(
        "per report in mocap_node, us: "
        + ", ".join(f"{stage} {us:.1f}" for stage, us in stages.items())
        + f"; total {sum(stages.values()):.1f} (bare unpack {1e6 / baseline:.1f})"
    )
    echo = bench_echo()
    latency, sent = bench_latency()
    print(
        f"latency server send -> tip_pose received, {RATE_HZ:.0f} Hz, {len(latency)}/{sent} "
        f"received: median {np.median(latency):.3f} ms, p99 {np.percentile(latency, 99):.3f} ms"
    )
    print(
        f"bare TCP echo round trip on loopback, {RATE_HZ:.0f} Hz, {len(echo)} messages: "
        f"median {np.median(echo):.3f} ms, p99 {np.percentile(echo, 99):.3f} ms"
    )
    print(
        f"        ratio mocap latency/echo round trip: median "
        f"{np.median(latency) / np.median(echo):.1f}, p99 "
        f"{np.percentile(latency, 99) / np.percentile(echo, 99):.1f}"
    )


if __name__ == "__main__":
    main()
