"""Dataset conversion: ``from_bags`` beside a bare rosbags read of the same bag.

Writes a campaign-shaped bag (one pressure_command per 3-s frame, valve_state and
tip_pose at 2 Hz as fake_hardware publishes them, some /clock), then times
``softarm_ik.data.dataset.from_bags`` on it against rosbags' ``Reader`` only iterating
the raw messages (the least any converter must do), and against rosbags reading
plus deserializing the three topics.

``--real-arm [FRAMES]`` (default 1,200) writes what the real arm's node set records
instead (tip_pose at 360 Hz, valve_state at 50 Hz) and measures each of the two in a
process of its own: its time and its peak resident memory above the process's start,
per message. A ten-hour campaign is some 12,000 frames of it.
"""

from __future__ import annotations

import json
import multiprocessing
import resource
import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader

from softarm_bag import BagWriter, TopicInfo, typestore
from softarm_common.qos import qos_profile
from softarm_ik.data.dataset import from_bags
from softarm_sim import SimulatorConfig

FRAME_NS = 3 * 10**9


def make_bag(path: Path, frames: int, pose_hz: int, state_hz: int, clock: bool) -> int:
    """Write the bag; return how many messages it holds."""
    store = typestore()
    t = store.types
    # The packaged simulated arm's record: a dataset must know its arm.
    arm = json.dumps(SimulatorConfig.default().record(0))
    writer = BagWriter(path, custom_data={"softarm_arm_config": arm})
    topics = {
        "/softarm/pressure_command": "softarm_msgs/msg/PressureCommand",
        "/softarm/valve_state": "softarm_msgs/msg/ValveState",
        "/softarm/tip_pose": "geometry_msgs/msg/PoseStamped",
        "/clock": "rosgraph_msgs/msg/Clock",
    }
    for name, msgtype in topics.items():
        writer.add_topic(TopicInfo(name, msgtype, [qos_profile()]))

    def header(ns: int):
        return t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
            frame_id="softarm_base",
        )

    def stamped(data: bytes, ns: int) -> bytes:
        """``data`` (a message that starts with a stamp) stamped ``ns`` instead."""
        return data[:4] + struct.pack("<iI", ns // 10**9, ns % 10**9) + data[12:]

    pose = t["geometry_msgs/msg/PoseStamped"](
        header=header(0),
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=0.1, y=0.0, z=0.3),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    pose_data = bytes(store.serialize_cdr(pose, "geometry_msgs/msg/PoseStamped"))
    clock_msg = t["rosgraph_msgs/msg/Clock"](clock=header(0).stamp)
    clock_data = bytes(store.serialize_cdr(clock_msg, "rosgraph_msgs/msg/Clock"))
    rng = np.random.default_rng(0)
    count = 0
    for k in range(frames):
        tk = 10**9 + k * FRAME_NS
        cmd = rng.uniform(0, 250, 6)
        msg = t["softarm_msgs/msg/PressureCommand"](header=header(tk), pressure_kpa=cmd)
        writer.write(
            "/softarm/pressure_command",
            bytes(store.serialize_cdr(msg, "softarm_msgs/msg/PressureCommand")),
            tk,
            tk,
        )
        state = t["softarm_msgs/msg/ValveState"](
            header=header(0),
            commanded_kpa=cmd,
            measured_kpa=cmd,
            enabled=True,
            status=0,
            detail="",
        )
        state_data = bytes(store.serialize_cdr(state, "softarm_msgs/msg/ValveState"))
        events = [(j * FRAME_NS // (3 * state_hz), "state") for j in range(1, 3 * state_hz + 1)]
        events += [(j * FRAME_NS // (3 * pose_hz), "pose") for j in range(1, 3 * pose_hz + 1)]
        for offset, kind in sorted(events):
            s = tk + offset
            if kind == "state":
                writer.write("/softarm/valve_state", stamped(state_data, s), s, s)
                continue
            writer.write("/softarm/tip_pose", stamped(pose_data, s), s, s)
            count += 1
            if clock:
                writer.write("/clock", stamped(clock_data, s), s, s)
                count += 1
        count += 1 + 3 * state_hz
    writer.close()
    return count


def best_of(runs: int, work) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return min(times)


def campaign_shaped(frames: int) -> None:
    """The speed of ``from_bags`` against rosbags on the bag of a simulated campaign."""
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench"
        messages = make_bag(bag, frames, pose_hz=2, state_hz=2, clock=True)
        size_mb = sum(f.stat().st_size for f in bag.glob("*.mcap")) / 1e6

        def bare() -> None:
            with Reader(bag) as reader:
                for _ in reader.messages():
                    pass

        store = typestore()
        wanted = {"/softarm/pressure_command", "/softarm/valve_state", "/softarm/tip_pose"}

        def rosbags_deserialize() -> None:
            with Reader(bag) as reader:
                connections = [c for c in reader.connections if c.topic in wanted]
                for connection, _t, raw in reader.messages(connections=connections):
                    store.deserialize_cdr(raw, connection.msgtype)

        dataset = from_bags([bag])
        assert len(dataset) == frames
        t_bare = best_of(3, bare)
        t_deser = best_of(3, rosbags_deserialize)
        t_ours = best_of(3, lambda: from_bags([bag]))
    print(f"bag: {frames} frames, {messages} messages, {size_mb:.1f} MB")
    print(f"rosbags raw read (baseline): {t_bare:.3f} s  {messages / t_bare:,.0f} msg/s")
    print(f"rosbags read + deserialize 3 topics: {t_deser:.3f} s")
    print(
        f"from_bags (dataset of {frames} frames): {t_ours:.3f} s  {messages / t_ours:,.0f} msg/s"
        f"  {frames / t_ours:,.0f} frames/s"
    )
    print(f"ratio from_bags / raw read: {t_ours / t_bare:.2f}x the time")
    print(f"ratio from_bags / read + deserialize: {t_ours / t_deser:.2f}x the time")


def _measure(job: str, bag: str, out: multiprocessing.Queue) -> None:
    """Run ``job`` on ``bag`` in this fresh process; put its time and peak RSS growth, MB."""
    start_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    start = time.perf_counter()
    if job == "bare":
        with Reader(Path(bag)) as reader:
            for _ in reader.messages():
                pass
    else:
        from_bags([bag])
    seconds = time.perf_counter() - start
    out.put((seconds, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024 - start_mb))


def in_own_process(job: str, bag: Path) -> tuple[float, float]:
    """``_measure`` in a spawned process, so each peak is its own."""
    context = multiprocessing.get_context("spawn")
    out = context.Queue()
    process = context.Process(target=_measure, args=(job, str(bag), out))
    process.start()
    result = out.get(timeout=600)
    process.join()
    return result


def real_arm(frames: int) -> None:
    """Time and memory of ``from_bags`` on what the real arm records, beside rosbags."""
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench"
        messages = make_bag(bag, frames, pose_hz=360, state_hz=50, clock=False)
        size_mb = sum(f.stat().st_size for f in bag.glob("*.mcap")) / 1e6
        t_bare, mb_bare = in_own_process("bare", bag)
        t_ours, mb_ours = in_own_process("from_bags", bag)
    print(f"real-arm bag: {frames} frames, {messages:,} messages, {size_mb:.0f} MB")
    for name, seconds, mb in (
        ("rosbags raw read (baseline)", t_bare, mb_bare),
        ("from_bags", t_ours, mb_ours),
    ):
        print(
            f"{name}: {seconds:.2f} s, peak memory +{mb:.0f} MB "
            f"({mb * 2**20 / messages:.0f} bytes a message)"
        )
    print(f"ratio from_bags / raw read: {t_ours / t_bare:.2f}x the time")


def main() -> None:
    args = sys.argv[1:]
    if args and args[0] == "--real-arm":
        real_arm(int(args[1]) if len(args) > 1 else 1200)
    else:
        campaign_shaped(int(args[0]) if args else 13_000)


if __name__ == "__main__":
    main()
