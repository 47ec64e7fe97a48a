"""Dataset conversion speed: ``from_bags`` beside a bare rosbags read of the same bag.

Writes a campaign-shaped bag (one pressure_command per 3-s frame, valve_state and
tip_pose at 2 Hz as fake_hardware publishes them, some /clock), then times
``softarm_ik.data.dataset.from_bags`` on it against rosbags' ``Reader`` only iterating
the raw messages (the least any converter must do), and against rosbags reading
plus deserializing the three topics.
"""

from __future__ import annotations

import json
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

FRAMES = int(sys.argv[1]) if len(sys.argv) > 1 else 13_000
PER_FRAME = 6  # 2 Hz for 3 s


def make_bag(path: Path) -> int:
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

    rng = np.random.default_rng(0)
    count = 0
    for k in range(FRAMES):
        tk = 10**9 + k * 3 * 10**9
        cmd = rng.uniform(0, 250, 6)
        msg = t["softarm_msgs/msg/PressureCommand"](header=header(tk), pressure_kpa=cmd)
        data = bytes(store.serialize_cdr(msg, "softarm_msgs/msg/PressureCommand"))
        writer.write("/softarm/pressure_command", data, tk, tk)
        count += 1
        for j in range(1, PER_FRAME + 1):
            s = tk + j * 500_000_000
            state = t["softarm_msgs/msg/ValveState"](
                header=header(s),
                commanded_kpa=cmd,
                measured_kpa=cmd,
                enabled=True,
                status=0,
                detail="",
            )
            data = bytes(store.serialize_cdr(state, "softarm_msgs/msg/ValveState"))
            writer.write("/softarm/valve_state", data, s, s)
            pose = t["geometry_msgs/msg/PoseStamped"](
                header=header(s),
                pose=t["geometry_msgs/msg/Pose"](
                    position=t["geometry_msgs/msg/Point"](x=0.1, y=0.0, z=0.3),
                    orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                ),
            )
            data = bytes(store.serialize_cdr(pose, "geometry_msgs/msg/PoseStamped"))
            writer.write("/softarm/tip_pose", data, s, s)
            clock = t["rosgraph_msgs/msg/Clock"](clock=header(s).stamp)
            data = bytes(store.serialize_cdr(clock, "rosgraph_msgs/msg/Clock"))
            writer.write("/clock", data, s, s)
            count += 3
    writer.close()
    return count


def best_of(runs: int, work) -> float:
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        work()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bench"
        messages = make_bag(bag)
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
        assert len(dataset) == FRAMES
        t_bare = best_of(3, bare)
        t_deser = best_of(3, rosbags_deserialize)
        t_ours = best_of(3, lambda: from_bags([bag]))
    print(f"bag: {FRAMES} frames, {messages} messages, {size_mb:.1f} MB")
    print(f"rosbags raw read (baseline): {t_bare:.3f} s  {messages / t_bare:,.0f} msg/s")
    print(f"rosbags read + deserialize 3 topics: {t_deser:.3f} s")
    print(
        f"from_bags (dataset of {FRAMES} frames): {t_ours:.3f} s  {messages / t_ours:,.0f} msg/s"
        f"  {FRAMES / t_ours:,.0f} frames/s"
    )
    print(f"ratio from_bags / raw read: {t_ours / t_bare:.2f}x the time")
    print(f"ratio from_bags / read + deserialize: {t_ours / t_deser:.2f}x the time")


if __name__ == "__main__":
    main()
