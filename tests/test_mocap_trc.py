"""TRC import: a generated XINGYING export becomes a bag whose poses are the known ones."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from harness import executable
from softarm_common.errors import ConfigError
from softarm_mocap.frames import Y_UP_TO_Z_UP, Pose, tip_in_base
from softarm_mocap.trc import convert, main, read_trc

LAYOUT_MM = {
    "Base": {"Base:B1": [40, 0, 0], "Base:B2": [-20, 35, 0], "Base:B3": [-20, -35, 10]},
    "Tip": {
        "Tip:T1": [15, 0, 0],
        "Tip:T2": [0, 25, 0],
        "Tip:T3": [-10, -10, 5],
        "Tip:T4": [0, 0, 30],
    },
}
N = 20
RATE = 100.0


def axis_angle(axis, degrees: float) -> np.ndarray:
    half = math.radians(degrees) / 2
    unit = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.array([*(unit * math.sin(half)), math.cos(half)])


def true_poses(i: int) -> dict[str, Pose]:
    """World (Z-up) poses of both bodies in frame i: the tip swings about the base."""
    base = Pose.of([0.5, 0.2, 1.0], axis_angle((0, 0, 1), 30))
    tip_rel = Pose.of([0.02 * i, 0.0, 0.25], axis_angle((1, 0.5, 0), 3 * i))
    return {"Base": base, "Tip": base.compose(tip_rel)}


def write_trc(path: Path, y_up: bool = False) -> None:
    markers = [m for body in LAYOUT_MM.values() for m in body]
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate"
        "\tOrigDataStartFrame\tOrigNumFrames",
        f"{RATE:.2f}\t{RATE:.2f}\t{N}\t{len(markers)}\tmm\t{RATE:.2f}\t1\t{N}",
        "Frame#\tTime\t" + "\t\t\t".join(markers) + "\t\t",
        "\t\t" + "\t".join(f"X{k}\tY{k}\tZ{k}" for k in range(1, len(markers) + 1)),
        "",
    ]
    to_file = Y_UP_TO_Z_UP.inverse() if y_up else Pose.identity()
    for i in range(N):
        poses = true_poses(i)
        cells = []
        for body, layout in LAYOUT_MM.items():
            for marker, local in layout.items():
                world = poses[body].transform(np.asarray(local) * 1e-3)
                xyz = to_file.transform(world) * 1e3
                if (i == 5 and marker == "Tip:T2") or (i == 8 and marker == "Base:B1"):
                    cells += ["", "", ""]  # marker not seen
                else:
                    cells += [f"{v:.6f}" for v in xyz]
        row = [str(i + 1), f"{i / RATE:.5f}", *cells]
        if i == 11:
            row = row[:-3]  # a short row: the last marker's cells left off
        lines.append("\t".join(row))
    path.write_text("\n".join(lines) + "\n")


def read_bag(path: Path) -> dict[str, list]:
    store = get_typestore(Stores.ROS2_JAZZY)
    out: dict[str, list] = {}
    with Reader(path) as reader:
        for connection, timestamp, raw in reader.messages():
            msg = store.deserialize_cdr(raw, connection.msgtype)
            out.setdefault(connection.topic, []).append((timestamp, msg))
    return out


def pose_of(msg) -> Pose:
    p, q = msg.pose.position, msg.pose.orientation
    return Pose(np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w]))


def assert_same(a: Pose, b: Pose, tol: float = 1e-6) -> None:
    np.testing.assert_allclose(a.position, b.position, atol=tol)
    assert abs(abs(float(np.dot(a.orientation, b.orientation))) - 1) < tol


@pytest.mark.parametrize("y_up", [False, True])
def test_trc_with_layout_recovers_known_poses(tmp_path: Path, y_up: bool) -> None:
    trc = tmp_path / "capture.trc"
    write_trc(trc, y_up=y_up)
    layout = tmp_path / "layout.yaml"
    layout.write_text(yaml.safe_dump(LAYOUT_MM))
    code = main(
        [
            str(trc),
            str(tmp_path / "bag"),
            "--tip",
            "Tip",
            "--base",
            "Base",
            "--layout",
            str(layout),
            "--up-axis",
            "y" if y_up else "z",
            "--start-time-s",
            "1000",
        ]
    )
    assert code == 0
    bag = read_bag(tmp_path / "bag")
    assert set(bag) == {"/softarm/bodies/Base", "/softarm/bodies/Tip", "/softarm/tip_pose"}
    # Frame 5 lacks a tip marker, frame 8 a base marker, frame 11 the last tip marker.
    tip_frames = [i for i in range(N) if i not in (5, 11)]
    base_frames = [i for i in range(N) if i != 8]
    tip_pose_frames = [i for i in tip_frames if i in base_frames]
    assert [round((t * 1e-9 - 1000) * RATE) for t, _ in bag["/softarm/tip_pose"]] == (
        tip_pose_frames
    )
    assert len(bag["/softarm/bodies/Base"]) == len(base_frames)
    for i, (timestamp, msg) in zip(tip_frames, bag["/softarm/bodies/Tip"], strict=True):
        assert msg.header.frame_id == "world"
        assert timestamp == round((1000 + i / RATE) * 1e9)
        assert_same(pose_of(msg), true_poses(i)["Tip"])
    for i, (_t, msg) in zip(tip_pose_frames, bag["/softarm/tip_pose"], strict=True):
        assert msg.header.frame_id == "softarm_base"
        truth = tip_in_base(true_poses(i)["Base"], true_poses(i)["Tip"])
        assert_same(pose_of(msg), truth)


def test_trc_without_layout_uses_the_first_complete_frame(tmp_path: Path) -> None:
    trc = tmp_path / "capture.trc"
    write_trc(trc)
    summary = convert(trc, tmp_path / "bag")  # bodies from Body:Marker names
    assert summary.frames == N
    assert summary.skipped == {
        "Base.missing_markers": 1,
        "Base.bad_fit": 0,
        "Tip.missing_markers": 2,
        "Tip.bad_fit": 0,
    }
    assert summary.written == {"/softarm/bodies/Base": N - 1, "/softarm/bodies/Tip": N - 2}
    tips = read_bag(tmp_path / "bag")["/softarm/bodies/Tip"]
    # Body frame = the first frame's marker centroid with world axes: the motion
    # relative to frame 0 is the true one.
    first, later = pose_of(tips[0][1]), pose_of(tips[-1][1])
    truth0, truth = true_poses(0)["Tip"], true_poses(N - 1)["Tip"]
    np.testing.assert_allclose(first.orientation, [0, 0, 0, 1], atol=1e-9)
    assert_same(
        first.inverse().compose(later), _centred(truth0).inverse().compose(_centred(truth))
    )


def _centred(pose: Pose) -> Pose:
    """The pose of the tip's marker-centroid frame with frame-0 world axes."""
    centroid = np.mean(list(LAYOUT_MM["Tip"].values()), axis=0) * 1e-3
    frame0 = true_poses(0)["Tip"]
    # centroid frame = body pose * translate(centroid) * rotate(frame0^-1 orientation)
    offset = Pose(centroid, frame0.inverse().orientation)
    return pose.compose(offset)


def test_malformed_trc_files_name_file_and_line(tmp_path: Path) -> None:
    trc = tmp_path / "capture.trc"
    write_trc(trc)
    lines = trc.read_text().splitlines()
    lines[10] = lines[10].replace("\t", "\tx1.5", 3)
    trc.write_text("\n".join(lines))
    with pytest.raises(ConfigError, match=r"capture\.trc:11: not a number"):
        read_trc(trc)
    other = tmp_path / "other.csv"
    other.write_text("a,b,c\n1,2,3\n")
    with pytest.raises(ConfigError, match=r"other\.csv:1: not a TRC file"):
        read_trc(other)
    # The installed console script reports it as one line and exit code 2.
    result = subprocess.run(
        [str(executable("softarm_mocap", "trc_to_bag")), str(trc), str(tmp_path / "bag")],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 2
    assert "capture.trc:11: not a number" in result.stderr
    assert not (tmp_path / "bag").exists()
