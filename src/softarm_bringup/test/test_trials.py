"""Pick-and-place trials are scored from the bag: the object's last pose, the place point."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from softarm_bag import typestore
from softarm_bringup.trials import (
    TrialResult,
    last_object_position,
    pick_and_place_points,
    trials_table,
)
from softarm_common.errors import ConfigError
from softarm_ik.tasks.taskfile import parse_task

STORE = typestore("geometry_msgs/msg/PoseStamped")
POSE = STORE.types["geometry_msgs/msg/PoseStamped"]
HEADER = STORE.types["std_msgs/msg/Header"]
TIME = STORE.types["builtin_interfaces/msg/Time"]
POINT = STORE.types["geometry_msgs/msg/Point"]
QUAT = STORE.types["geometry_msgs/msg/Quaternion"]
POSE_BODY = STORE.types["geometry_msgs/msg/Pose"]


def pose(x: float, y: float, z: float):
    return POSE(
        HEADER(TIME(0, 0), "softarm_base"),
        POSE_BODY(POINT(x, y, z), QUAT(0.0, 0.0, 0.0, 1.0)),
    )


def test_pick_and_place_points_are_the_grip_and_the_release_after_it() -> None:
    task = parse_task(
        {
            "name": "t",
            "steps": [
                {"name": "a", "target": [0.0, 0.0, 0.3], "action": "release"},
                {"name": "b", "target": [0.01, 0.0, 0.3], "action": "grip"},
                {"name": "c", "target": [0.02, 0.0, 0.3], "action": "release"},
            ],
        }
    )
    pick, place = pick_and_place_points(task)
    assert pick.tolist() == [0.01, 0.0, 0.3] and place.tolist() == [0.02, 0.0, 0.3]
    with pytest.raises(ConfigError, match="no grip step"):
        pick_and_place_points(parse_task({"name": "n", "steps": [{"target": [0, 0, 0.3]}]}))


def test_the_object_is_where_its_last_pose_says(tmp_path: Path) -> None:
    bag = tmp_path / "trial"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        objects = writer.add_connection(
            "/softarm/object_pose", "geometry_msgs/msg/PoseStamped", typestore=STORE
        )
        tips = writer.add_connection(
            "/softarm/tip_pose", "geometry_msgs/msg/PoseStamped", typestore=STORE
        )
        for i, (x, tip) in enumerate([(0.05, 0.05), (0.0, 0.0), (-0.02, -0.03)]):
            writer.write(
                objects, i * 10, STORE.serialize_cdr(pose(x, 0.0, 0.29), POSE.__msgtype__)
            )
            writer.write(
                tips, i * 10 + 1, STORE.serialize_cdr(pose(tip, 0.0, 0.3), POSE.__msgtype__)
            )
    assert np.allclose(last_object_position(bag), [-0.02, 0.0, 0.29])


def test_a_trial_succeeds_only_finished_and_within_tolerance() -> None:
    place = np.array([0.0, 0.0, 0.3])
    near = TrialResult("a", 1, True, place + np.array([0.014, 0.0, 0.0]), place, None)
    far = TrialResult("b", 2, True, place + np.array([0.016, 0.0, 0.0]), place, None)
    stopped = TrialResult("c", 3, False, place, place, None, "task_node exited with code 1")
    unseen = TrialResult("d", 4, True, None, place, None)
    assert [r.succeeded() for r in (near, far, stopped, unseen)] == [True, False, False, False]
    table = trials_table([near, far, stopped, unseen])
    assert "1 of 4 trials placed the object within tolerance" in table
    assert "| 2 | yes | 16.0 | no |" in table and "not seen" in table
