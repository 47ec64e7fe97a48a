"""Offline mocap: a XINGYING TRC marker export turned into a rosbag2 MCAP bag of poses.

A TRC file holds a few header rows (``PathFileType``, then the names and values
of ``DataRate ... Units ...``), a ``Frame#  Time  <marker> ...`` row, an
``X1 Y1 Z1 ...`` row, and one tab-separated row per frame with X, Y, Z per
marker (usually mm; a cell is empty where the marker was not seen).

Each rigid body's pose is fitted from its markers (Kabsch) against the body's
marker layout: given (in a YAML file, mm, body frame), or taken from the first
frame where all its markers are seen (origin at their centroid, axes parallel
to the world's then). A frame where a body misses a marker, or fits badly, is
skipped for that body and counted. The bag gets ``bodies/<name>``
(PoseStamped, frame ``world``, Z-up, metres) for every body and, given a tip
and a base body, ``tip_pose`` (frame ``softarm_base``) as mocap_node publishes.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from softarm_bag import BagWriter, TopicInfo, typestore
from softarm_common.cli import command_main
from softarm_common.errors import ConfigError
from softarm_common.qos import qos_profile
from softarm_mocap.bodies import topic_token
from softarm_mocap.frames import Y_UP_TO_Z_UP, Pose, fit_rigid, tip_in_base

#: Metres per unit of the TRC ``Units`` field.
UNIT_SCALE = {"mm": 0.001, "cm": 0.01, "m": 1.0}
POSE_TYPE = "geometry_msgs/msg/PoseStamped"


@dataclass
class TrcData:
    """Marker trajectories: ``positions`` (frames, markers, 3) in metres, NaN where unseen."""

    path: Path
    markers: list[str]
    frames: np.ndarray
    times_s: np.ndarray
    positions: np.ndarray
    units: str
    rate_hz: float | None


@dataclass
class BodyPoses:
    """One rigid body's fitted world poses; ``valid`` False where the frame was skipped."""

    name: str
    markers: list[str]
    layout_m: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    valid: np.ndarray
    missing: int = 0
    bad_fit: int = 0


@dataclass
class ImportSummary:
    """What an import wrote and skipped."""

    frames: int
    written: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)


def _error(path: Path, line: int, what: str) -> ConfigError:
    return ConfigError(f"{path}:{line}: {what}")


def read_trc(path: str | Path) -> TrcData:
    """Read a TRC file; raise ``ConfigError`` naming the file and line of any defect."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8-sig", errors="replace").splitlines()
    except OSError as error:
        raise ConfigError(f"cannot read TRC file {path}: {error.strerror}") from None
    if not lines or not lines[0].startswith("PathFileType"):
        raise _error(path, 1, "not a TRC file: the first row must start with 'PathFileType'")
    header_row = next((i for i, line in enumerate(lines) if line.startswith("Frame#")), None)
    if header_row is None:
        raise _error(path, len(lines), "no 'Frame#' row: the marker header is missing")
    units, rate = _units_and_rate(path, lines[:header_row])
    cells = lines[header_row].split("\t")
    if len(cells) < 3 or cells[1].strip() != "Time":
        raise _error(path, header_row + 1, "the header row must be 'Frame#<TAB>Time<TAB>names'")
    markers = [name.strip() for name in cells[2::3] if name.strip()]
    if not markers:
        raise _error(path, header_row + 1, "no marker names after 'Frame#' and 'Time'")
    if len(set(markers)) != len(markers):
        raise _error(path, header_row + 1, f"marker names repeat: {markers}")
    frames, times, rows = [], [], []
    width = 2 + 3 * len(markers)
    for number, line in enumerate(lines[header_row + 2 :], start=header_row + 3):
        if not line.strip():
            continue
        row = line.rstrip("\r\n").split("\t") if "\t" in line else line.split()
        if len(row) > width and any(c.strip() for c in row[width:]):
            raise _error(path, number, f"{len(row)} columns, more than {width} for {markers}")
        row += [""] * (width - len(row))
        try:
            frames.append(int(float(row[0])))
            times.append(float(row[1]))
            rows.append([float(c) if c.strip() else math.nan for c in row[2:width]])
        except ValueError as error:
            raise _error(path, number, f"not a number: {error}") from None
    if not rows:
        raise _error(path, len(lines), "no data rows after the header")
    positions = np.asarray(rows).reshape(len(rows), len(markers), 3) * UNIT_SCALE[units]
    return TrcData(path, markers, np.asarray(frames), np.asarray(times), positions, units, rate)


def _units_and_rate(path: Path, header: list[str]) -> tuple[str, float | None]:
    """The ``Units`` and ``DataRate`` values of the header rows (mm and None if absent)."""
    for index, line in enumerate(header[:-1]):
        names = [c.strip() for c in line.split("\t")]
        if "Units" in names:
            values = [c.strip() for c in header[index + 1].split("\t")]
            column = names.index("Units")
            units = values[column] if column < len(values) else ""
            if units not in UNIT_SCALE:
                raise _error(path, index + 2, f"units {units!r} not one of {list(UNIT_SCALE)}")
            rate = None
            if "DataRate" in names and names.index("DataRate") < len(values):
                try:
                    rate = float(values[names.index("DataRate")])
                except ValueError:
                    raise _error(path, index + 2, "DataRate is not a number") from None
            return units, rate
    return "mm", None


def load_layouts(path: str | Path) -> dict[str, dict[str, list[float]]]:
    """Read marker layouts: ``{body: {marker: [x, y, z] in mm in the body frame}}``."""
    path = Path(path)
    try:
        layouts = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ConfigError(f"cannot read layout file {path}: {error}") from None
    if not isinstance(layouts, dict) or not all(isinstance(v, dict) for v in layouts.values()):
        raise ConfigError(f"{path}: expected {{body: {{marker: [x, y, z] mm}}}}")
    return layouts


def fit_bodies(
    data: TrcData,
    bodies: dict[str, list[str]],
    layouts: dict[str, dict[str, list[float]]] | None = None,
    up_axis: str = "z",
    max_residual_m: float = 0.005,
) -> dict[str, BodyPoses]:
    """Fit each body's world pose (Z-up) in every frame where all its markers are seen."""
    positions = data.positions
    if up_axis == "y":
        positions = Y_UP_TO_Z_UP.transform(positions)
    poses = {}
    for name, markers in bodies.items():
        unknown = [m for m in markers if m not in data.markers]
        if unknown:
            raise ConfigError(
                f"{data.path}: body {name!r} markers {unknown} not in {data.markers}"
            )
        if len(markers) < 3:
            raise ConfigError(f"body {name!r} needs at least 3 markers, got {markers}")
        observed = positions[:, [data.markers.index(m) for m in markers], :]
        complete = ~np.isnan(observed).any(axis=(1, 2))
        if layouts and name in layouts:
            layout = _layout(name, markers, layouts[name])
        elif complete.any():
            first = observed[int(np.argmax(complete))]
            layout = first - first.mean(axis=0)
        else:
            raise ConfigError(f"{data.path}: body {name!r} never has all of {markers} seen")
        n = len(data.frames)
        body_poses = BodyPoses(
            name,
            markers,
            layout,
            np.full((n, 3), np.nan),
            np.full((n, 4), np.nan),
            np.zeros(n, bool),
        )
        for i in range(n):
            if not complete[i]:
                body_poses.missing += 1
                continue
            pose, rms = fit_rigid(layout, observed[i])
            if rms > max_residual_m:
                body_poses.bad_fit += 1
                continue
            body_poses.positions[i], body_poses.orientations[i], body_poses.valid[i] = (
                pose.position,
                pose.orientation,
                True,
            )
        poses[name] = body_poses
    return poses


def _layout(body: str, markers: list[str], layout: dict[str, list[float]]) -> np.ndarray:
    missing = [m for m in markers if m not in layout]
    if missing:
        raise ConfigError(f"layout of body {body!r} has no position for markers {missing}")
    return np.asarray([layout[m] for m in markers], dtype=float) * UNIT_SCALE["mm"]


def write_bag(
    path: str | Path,
    times_s: np.ndarray,
    poses: dict[str, BodyPoses],
    *,
    tip: str = "",
    base: str = "",
    start_time_s: float = 0.0,
) -> dict[str, int]:
    """Write the poses into a new rosbag2 (version 9, MCAP) at ``path``; return counts."""
    store = typestore(POSE_TYPE)
    pose_stamped = store.types[POSE_TYPE]
    header_t = store.types["std_msgs/msg/Header"]
    time_t = store.types["builtin_interfaces/msg/Time"]
    pose_t = store.types["geometry_msgs/msg/Pose"]
    point_t = store.types["geometry_msgs/msg/Point"]
    quat_t = store.types["geometry_msgs/msg/Quaternion"]

    def message(pose: Pose, frame_id: str, stamp_ns: int) -> bytes:
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        msg = pose_stamped(
            header=header_t(stamp=time_t(sec=sec, nanosec=nanosec), frame_id=frame_id),
            pose=pose_t(
                position=point_t(*(float(v) for v in pose.position)),
                orientation=quat_t(*(float(v) for v in pose.orientation)),
            ),
        )
        return bytes(store.serialize_cdr(msg, POSE_TYPE))

    writer = BagWriter(path)
    topics = {name: f"/softarm/bodies/{topic_token(name)}" for name in poses}
    tip_topic = "/softarm/tip_pose" if tip and base else None
    for topic in [*topics.values(), *([tip_topic] if tip_topic else [])]:
        writer.add_topic(TopicInfo(topic, POSE_TYPE, [_QOS]))
    try:
        for i, t in enumerate(times_s):
            stamp = round((start_time_s + float(t)) * 1e9)
            for name, body_poses in poses.items():
                if body_poses.valid[i]:
                    pose = Pose(body_poses.positions[i], body_poses.orientations[i])
                    writer.write(topics[name], message(pose, "world", stamp), stamp, stamp)
            if tip_topic is not None and poses[tip].valid[i] and poses[base].valid[i]:
                pose = tip_in_base(
                    Pose(poses[base].positions[i], poses[base].orientations[i]),
                    Pose(poses[tip].positions[i], poses[tip].orientations[i]),
                )
                writer.write(tip_topic, message(pose, "softarm_base", stamp), stamp, stamp)
    finally:
        metadata = writer.close()
    return {topic: count for topic, count in metadata.counts.items() if count}


#: What mocap_node offers for poses: best effort, shallow.
_QOS = qos_profile(depth=5, reliability="best_effort")


def _parse_body(text: str) -> tuple[str, list[str]]:
    name, _, markers = text.partition("=")
    if not name or not markers:
        raise argparse.ArgumentTypeError(f"--body wants NAME=MARKER,MARKER,MARKER, got {text!r}")
    return name, [m.strip() for m in markers.split(",") if m.strip()]


def convert(
    trc_path: str | Path,
    bag_path: str | Path,
    bodies: dict[str, list[str]] | None = None,
    *,
    tip: str = "",
    base: str = "",
    layouts: dict[str, dict[str, list[float]]] | None = None,
    up_axis: str = "z",
    start_time_s: float = 0.0,
    max_residual_m: float = 0.005,
) -> ImportSummary:
    """Read ``trc_path``, fit the bodies and write the bag at ``bag_path``.

    Without ``bodies``, markers named ``Body:Marker`` are grouped by ``Body``.
    """
    data = read_trc(trc_path)
    if not bodies:
        bodies = {}
        for marker in data.markers:
            if ":" in marker:
                bodies.setdefault(marker.split(":", 1)[0], []).append(marker)
        if not bodies:
            raise ConfigError(
                f"{data.path}: name the bodies (--body NAME=M1,M2,M3): markers {data.markers} "
                f"are not named Body:Marker"
            )
    for role, name in (("tip", tip), ("base", base)):
        if name and name not in bodies:
            raise ConfigError(f"{role} body {name!r} is not one of the bodies {list(bodies)}")
    if bool(tip) != bool(base):
        raise ConfigError("tip_pose needs both a tip and a base body (or neither)")
    poses = fit_bodies(data, bodies, layouts, up_axis, max_residual_m)
    written = write_bag(
        bag_path, data.times_s, poses, tip=tip, base=base, start_time_s=start_time_s
    )
    skipped = {}
    for name, body_poses in poses.items():
        skipped[f"{name}.missing_markers"] = body_poses.missing
        skipped[f"{name}.bad_fit"] = body_poses.bad_fit
    return ImportSummary(len(data.frames), written, skipped)


@command_main("trc_to_bag")
def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``trc_to_bag``."""
    parser = argparse.ArgumentParser(prog="trc_to_bag", description=__doc__.split("\n\n")[0])
    parser.add_argument("trc", help="XINGYING TRC export")
    parser.add_argument("bag", help="bag directory to create (must not exist)")
    parser.add_argument(
        "--body",
        action="append",
        type=_parse_body,
        default=[],
        help="rigid body and its markers, NAME=M1,M2,M3 (repeat per body)",
    )
    parser.add_argument("--tip", default="", help="tip body: with --base, writes tip_pose")
    parser.add_argument("--base", default="", help="base body: tip_pose is in its frame")
    parser.add_argument("--layout", help="YAML {body: {marker: [x, y, z] mm}} marker layouts")
    parser.add_argument("--up-axis", choices=["y", "z"], default="z", help="the export's up axis")
    parser.add_argument("--start-time-s", type=float, default=0.0, help="stamp of Time = 0")
    parser.add_argument(
        "--max-residual-mm", type=float, default=5.0, help="skip fits worse than this RMS"
    )
    args = parser.parse_args(argv)
    bag = Path(args.bag).resolve()
    for given in filter(None, (args.trc, args.layout)):
        source = Path(given).resolve()
        if bag == source or bag in source.parents:
            raise ConfigError(
                f"the bag {args.bag} would be written over the input {given}: give a new "
                "directory elsewhere"
            )
    summary = convert(
        args.trc,
        args.bag,
        dict(args.body),
        tip=args.tip,
        base=args.base,
        layouts=load_layouts(args.layout) if args.layout else None,
        up_axis=args.up_axis,
        start_time_s=args.start_time_s,
        max_residual_m=args.max_residual_mm * 1e-3,
    )
    print(f"{summary.frames} frames -> {args.bag}")
    for topic, count in summary.written.items():
        print(f"  {topic}: {count} poses")
    for what, count in summary.skipped.items():
        if count:
            print(f"  skipped {what}: {count} frames")
    return 0
