"""Writing small campaign bags (pressure_command, valve_state, tip_pose) with chosen values.

With ``base_xyzw`` (one base orientation per frame), ``bodies/arm_base`` too.

Without ROS: ``BagWriter`` and the rosbags type store. One command every 3 s; valve
states 1, 2 and 2.9 s after each command (enabled, at the command) and a tip pose
2.5 s after it, so every frame is valid by the dataset's rules (``FrameRules``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from softarm_bag import BagWriter, TopicInfo, typestore
from softarm_common.qos import qos_profile
from softarm_sim import SimulatorConfig

NS = "/softarm"
PERIOD_NS = 3_000_000_000
T0_NS = 1_000_000_000
STORE = typestore()
_T = STORE.types


def _header(ns: int):
    return _T["std_msgs/msg/Header"](
        stamp=_T["builtin_interfaces/msg/Time"](
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000
        ),
        frame_id="softarm_base",
    )


def campaign_bag(
    path: Path,
    commands_kpa: np.ndarray | None = None,
    tips_m: np.ndarray | None = None,
    *,
    custom_data: Mapping[str, str] | None = None,
    stamps_ns: np.ndarray | None = None,
    base_xyzw: np.ndarray | None = None,
) -> Path:
    """A bag of ``len(commands_kpa)`` frames (default 8 frames of modest values)."""
    commands = np.asarray(
        commands_kpa if commands_kpa is not None else np.linspace(10, 80, 48).reshape(8, 6)
    )
    n = len(commands)
    tips = np.asarray(tips_m if tips_m is not None else np.tile([0.01, 0.0, 0.3], (n, 1)))
    stamps = stamps_ns if stamps_ns is not None else T0_NS + np.arange(n) * PERIOD_NS
    custom = {"softarm_arm_config": json.dumps(SimulatorConfig.default().record(0))}
    custom.update(custom_data or {})
    writer = BagWriter(path, custom_data=custom)
    for topic, msgtype in (
        ("pressure_command", "softarm_msgs/msg/PressureCommand"),
        ("valve_state", "softarm_msgs/msg/ValveState"),
        ("tip_pose", "geometry_msgs/msg/PoseStamped"),
    ):
        writer.add_topic(TopicInfo(f"{NS}/{topic}", msgtype, [qos_profile()]))
    if base_xyzw is not None:
        writer.add_topic(
            TopicInfo(f"{NS}/bodies/arm_base", "geometry_msgs/msg/PoseStamped", [qos_profile()])
        )

    def put(topic: str, msg: object, msgtype: str, ns: int) -> None:
        writer.write(f"{NS}/{topic}", bytes(STORE.serialize_cdr(msg, msgtype)), ns, ns)

    for k in range(n):
        tk = int(stamps[k])
        cmd = commands[k].astype(float)
        put(
            "pressure_command",
            _T["softarm_msgs/msg/PressureCommand"](header=_header(tk), pressure_kpa=cmd),
            "softarm_msgs/msg/PressureCommand",
            tk,
        )
        for after_ns in (1_000_000_000, 2_000_000_000, 2_900_000_000):
            state = _T["softarm_msgs/msg/ValveState"](
                header=_header(tk + after_ns),
                commanded_kpa=cmd,
                measured_kpa=cmd,
                enabled=True,
                status=0,
                detail="ok",
            )
            put("valve_state", state, "softarm_msgs/msg/ValveState", tk + after_ns)
        s = tk + 2_500_000_000
        x, y, z = (float(v) for v in tips[k])
        pose = _T["geometry_msgs/msg/PoseStamped"](
            header=_header(s),
            pose=_T["geometry_msgs/msg/Pose"](
                position=_T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
                orientation=_T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
        )
        put("tip_pose", pose, "geometry_msgs/msg/PoseStamped", s)
        if base_xyzw is not None:
            qx, qy, qz, qw = (float(v) for v in base_xyzw[k])
            world = _header(s)
            world.frame_id = "world"
            base = _T["geometry_msgs/msg/PoseStamped"](
                header=world,
                pose=_T["geometry_msgs/msg/Pose"](
                    position=_T["geometry_msgs/msg/Point"](x=0.4, y=0.0, z=1.0),
                    orientation=_T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
                ),
            )
            put("bodies/arm_base", base, "geometry_msgs/msg/PoseStamped", s)
    writer.close()
    return path
