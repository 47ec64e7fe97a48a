"""The training dataset: one row per 3-s frame, from bags or from the simulator.

A ``Dataset`` holds numpy arrays with one row per frame: ``time_s`` (when the
frame's command was applied), ``commanded_kpa`` and ``measured_kpa`` (N, 6),
``tip_position_m`` (N, 3) and ``tip_orientation_xyzw`` (N, 4) at the end of the
frame, ``valid`` (False where the mocap lost the tip) and ``episode`` (one per bag
or simulated run: sequence models must not run across a boundary). ``provenance``
says where the rows came from and ``arm_config`` which arm (with its
``fingerprint``), so a model trained on it can refuse another arm.

A file is one ``.npz``: the arrays plus a ``metadata`` entry holding JSON.

``from_bags`` makes one from recorded bags (one episode per bag) by the rule in
``ALIGNMENT_RULE``; ``from_simulation`` runs the collection protocol on the
simulated arm without ROS; ``main`` is the ``softarm_dataset`` command.
"""

from __future__ import annotations

import argparse
import json
import struct
import time
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from softarm_bag import (
    ARM_CONFIG_KEY,
    LOST_MESSAGES_KEY,
    METADATA_FILE,
    BagError,
    BagMetadata,
    bag_topics,
    read_messages,
)
from softarm_common.arm import (
    arm_differences,
    arm_label,
    check_same_arm,
    description_of,
    load_arm,
    upgrade_record,
)
from softarm_common.channels import N_CHANNELS
from softarm_common.cli import command_main
from softarm_common.errors import ConfigError
from softarm_ik.data.campaign import simulate_campaign
from softarm_ik.data.checks import (
    DatasetError,
    check_frames,
    check_output,
    check_period,
    check_values,
    custom_json,
)
from softarm_sim import SimulatorConfig

#: The alignment rule, recorded in every dataset's provenance.
ALIGNMENT_RULE = (
    "frame k = the k-th pressure_command (t_k = its header stamp); frame end "
    "e_k = min(t_k + period_s, t_(k+1)); measured_kpa = the last valve_state stamped in "
    "(t_k, e_k]; tip pose = the last valid tip_pose stamped in (t_k, e_k] (closest to "
    "e_k); no valid tip_pose: valid=False, pose NaN"
)

FORMAT_VERSION = 1

_ARRAYS: dict[str, tuple[tuple[int, ...], Any]] = {
    "time_s": ((), np.float64),
    "commanded_kpa": ((N_CHANNELS,), np.float64),
    "measured_kpa": ((N_CHANNELS,), np.float64),
    "tip_position_m": ((3,), np.float64),
    "tip_orientation_xyzw": ((4,), np.float64),
    "valid": ((), np.bool_),
    "episode": ((), np.int64),
}


@dataclass
class Dataset:
    """Frames of commanded and measured pressure with the tip pose at each frame's end."""

    time_s: np.ndarray
    commanded_kpa: np.ndarray
    measured_kpa: np.ndarray
    tip_position_m: np.ndarray
    tip_orientation_xyzw: np.ndarray
    valid: np.ndarray
    episode: np.ndarray
    provenance: dict[str, Any] = field(default_factory=dict)
    arm_config: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(np.asarray(self.time_s))
        for name, (shape, dtype) in _ARRAYS.items():
            array = np.ascontiguousarray(getattr(self, name), dtype=dtype)
            if array.shape != (n, *shape):
                raise DatasetError(
                    f"dataset array {name!r} has shape {array.shape}, expected {(n, *shape)}"
                )
            setattr(self, name, array)

    def __len__(self) -> int:
        return len(self.time_s)

    @property
    def fingerprint(self) -> str:
        """The arm configuration's fingerprint ("" when unknown)."""
        return str(self.arm_config.get("fingerprint", ""))

    @property
    def n_episodes(self) -> int:
        """How many distinct episodes the rows hold."""
        return len(np.unique(self.episode))

    def episodes(self) -> list[Dataset]:
        """One dataset per episode, in order of first appearance."""
        _, first = np.unique(self.episode, return_index=True)
        return [self.select(self.episode == self.episode[i]) for i in sorted(first)]

    def select(self, rows: np.ndarray | slice) -> Dataset:
        """Return the rows ``rows`` (a mask, indices or a slice) as a new dataset."""
        return Dataset(
            **{name: getattr(self, name)[rows] for name in _ARRAYS},
            provenance=dict(self.provenance),
            arm_config=dict(self.arm_config),
        )

    def save(self, path: str | Path) -> Path:
        """Write the dataset to ``path`` (``.npz`` is appended if missing); return it."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        metadata = {
            "format_version": FORMAT_VERSION,
            "provenance": self.provenance,
            "arm_config": self.arm_config,
        }
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with path.open("wb") as stream:
                np.savez(
                    stream,
                    metadata=np.array(json.dumps(metadata)),
                    **{name: getattr(self, name) for name in _ARRAYS},
                )
        except OSError as error:
            raise DatasetError(f"cannot write dataset {path}: {error.strerror}") from error
        return path

    @classmethod
    def load(cls, path: str | Path) -> Dataset:
        """Read a dataset written by ``save``."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                metadata = json.loads(str(data["metadata"]))
                arrays = {name: data[name] for name in _ARRAYS}
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as error:
            raise DatasetError(
                f"{path} is not a softarm dataset (truncated or another file?): {error}"
            ) from None
        if not isinstance(metadata, dict):
            raise DatasetError(f"{path}: its metadata is {type(metadata).__name__}, not a map")
        if metadata.get("format_version") != FORMAT_VERSION:
            raise DatasetError(
                f"{path}: dataset format {metadata.get('format_version')!r}, "
                f"this version reads {FORMAT_VERSION}"
            )
        for key in ("provenance", "arm_config"):
            if not isinstance(metadata.get(key), dict):
                raise DatasetError(
                    f"{path}: its metadata has no {key} (a map), which every dataset records"
                )
        arm = upgrade_record(metadata["arm_config"])
        return cls(**arrays, provenance=metadata["provenance"], arm_config=arm)

    @classmethod
    def concat(cls, datasets: Sequence[Dataset]) -> Dataset:
        """Join datasets of one arm; episodes are renumbered so none merge."""
        if not datasets:
            raise DatasetError("concat needs at least one dataset")
        for dataset in datasets[1:]:
            check_same_arm(
                datasets[0].arm_config,
                dataset.arm_config,
                "cannot concat datasets of different arms ({expected} and {actual})",
                error=DatasetError,
            )
        episodes = []
        offset = 0
        for dataset in datasets:
            _, relabelled = np.unique(dataset.episode, return_inverse=True)
            episodes.append(relabelled.reshape(-1) + offset)
            offset += dataset.n_episodes
        arrays = {
            name: np.concatenate([getattr(d, name) for d in datasets])
            for name in _ARRAYS
            if name != "episode"
        }
        return cls(
            **arrays,
            episode=np.concatenate(episodes),
            provenance={
                "concat": [d.provenance for d in datasets],
                "created": _now(),
                "alignment_rule": datasets[0].provenance.get("alignment_rule", ALIGNMENT_RULE),
            },
            arm_config=dict(datasets[0].arm_config),
        )

    def summary(self) -> str:
        """Return a few lines: frames, valid, episodes, pressure ranges and tip range in mm."""
        lines = [
            f"frames {len(self)}, valid {int(self.valid.sum())}, episodes {self.n_episodes}, "
            f"arm {self.fingerprint or 'unknown'}"
        ]
        if len(self):
            lines.append(
                "commanded kPa: "
                f"{np.nanmin(self.commanded_kpa):.1f} to {np.nanmax(self.commanded_kpa):.1f}"
            )
            if np.isfinite(self.measured_kpa).any():
                lines.append(
                    "measured kPa: "
                    f"{np.nanmin(self.measured_kpa):.1f} to {np.nanmax(self.measured_kpa):.1f}"
                )
            good = self.tip_position_m[self.valid]
            if len(good):
                lo, hi = good.min(axis=0) * 1000.0, good.max(axis=0) * 1000.0
                lines.append(
                    "tip mm: "
                    + ", ".join(f"{a} {lo[i]:.1f} to {hi[i]:.1f}" for i, a in enumerate("xyz"))
                )
            lines.append(f"time s: {self.time_s[0]:.1f} to {self.time_s[-1]:.1f}")
        return "\n".join(lines)


def from_simulation(
    config: Any = None,
    n_frames: int = 13_000,
    seed: int = 0,
    **kwargs: Any,
) -> Dataset:
    """Make a one-episode dataset from ``softarm_ik.data.campaign.simulate_campaign`` (no ROS).

    ``config`` is a ``softarm_sim.SimulatorConfig`` (None: the packaged simulated arm);
    ``kwargs`` go to ``simulate_campaign`` (``collection``, ``start_frame``, ``arm_seed``).
    """
    config = SimulatorConfig.default() if config is None else config
    arrays = simulate_campaign(config, n_frames, seed, **kwargs)
    return Dataset(
        **{name: getattr(arrays, name) for name in _ARRAYS if name != "episode"},
        episode=np.zeros(n_frames, dtype=np.int64),
        provenance={
            "source": "simulation",
            "collection": arrays.collection,
            "alignment_rule": "simulate_campaign: one mocap sample and one sensor reading "
            "at the end of each frame",
            "created": _now(),
        },
        arm_config=arrays.arm_config,
    )


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


#: The message type each role's topic must carry.
TOPIC_TYPES = {
    "command": "softarm_msgs/msg/PressureCommand",
    "state": "softarm_msgs/msg/ValveState",
    "pose": "geometry_msgs/msg/PoseStamped",
}
_TOPIC_NAMES = {"command": "pressure_command", "state": "valve_state", "pose": "tip_pose"}


def from_bags(
    paths: Sequence[str | Path],
    *,
    namespace: str = "/softarm",
    period_s: float | None = None,
    arm: dict[str, Any] | None = None,
) -> Dataset:
    """Make a dataset from recorded bags, one episode per bag, by ``ALIGNMENT_RULE``.

    The topics are ``pressure_command``, ``valve_state`` and ``tip_pose`` under
    ``namespace``. ``period_s`` defaults to the median interval between commands.
    The arm is the one the bags record (``custom_data`` ``softarm_arm_config``, written
    by the recorder); every bag must record the same arm. ``arm`` (a record,
    ``softarm_common.arm.load_arm``) is only checked against it. Raises
    ``DatasetError`` naming the bag and the problem: truncated, not a bag, a topic
    missing or of the wrong type, no arm or another arm.
    """
    if not paths:
        raise DatasetError("from_bags needs at least one bag")
    period_s = check_period(period_s)
    topics = {role: f"{namespace.rstrip('/')}/{name}" for role, name in _TOPIC_NAMES.items()}
    parts = [_episode(Path(p), i, topics, period_s) for i, p in enumerate(paths)]
    for part in parts:
        if not part.fingerprint:
            raise DatasetError(
                f"{part.provenance['bag']}: records no arm (custom_data {ARM_CONFIG_KEY!r}; "
                "recorded with arm 'none'?): a dataset must know its arm"
            )
    first = parts[0]
    for part in parts[1:]:
        if part.fingerprint != first.fingerprint:
            differences = arm_differences(first.arm_config, part.arm_config)
            why = ", ".join(differences) if differences else "the seed: another instance"
            raise DatasetError(
                f"the bags record different arms: {first.provenance['bag']} is "
                f"{arm_label(first.arm_config)}, {part.provenance['bag']} is "
                f"{arm_label(part.arm_config)} (differ in {why}); one dataset is one arm"
            )
    if arm is not None:
        check_same_arm(
            arm,
            first.arm_config,
            "the bags record arm {actual}, but the arm to check against is {expected}",
            error=DatasetError,
        )
    for part, path in zip(parts, paths, strict=True):
        check_values(part, str(path))
        check_frames(part, str(path))
    arrays = {name: np.concatenate([getattr(p, name) for p in parts]) for name in _ARRAYS}
    return Dataset(
        **arrays,
        provenance={
            "source": "bags",
            "bags": [str(Path(p).resolve()) for p in paths],
            "topics": topics,
            "episodes": [p.provenance for p in parts],
            "alignment_rule": ALIGNMENT_RULE,
            "created": _now(),
        },
        arm_config=dict(first.arm_config),
    )


def _episode(bag: Path, episode: int, topics: dict[str, str], period_s: float | None) -> Dataset:
    """One bag's frames (a dataset of one episode)."""
    wanted = {topic: role for role, topic in topics.items()}
    rows: dict[str, list[tuple[int, tuple[float, ...]]]] = {role: [] for role in topics}
    doubles = {"command": (0, 6), "state": (6, 12), "pose": (0, 7)}
    try:
        for message in read_messages(bag, wanted, strict=True):
            role = wanted[message.topic]
            if message.msgtype != TOPIC_TYPES[role]:
                raise DatasetError(
                    f"{bag}: topic {message.topic} is {message.msgtype or 'untyped'}, "
                    f"expected {TOPIC_TYPES[role]}"
                )
            start, stop = doubles[role]
            rows[role].append(_header_and_doubles(message.data, bag, start, stop))
    except BagError as error:
        raise DatasetError(f"{bag}: {error}") from error
    for role in ("command", "pose"):
        if not rows[role]:
            seen = bag_topics(bag)
            raise DatasetError(
                f"{bag}: no {TOPIC_TYPES[role]} messages on {topics[role]}; the bag has "
                + (", ".join(f"{t} ({m})" for t, m in sorted(seen.items())) or "no messages")
            )
    command_ns = np.array([r[0] for r in rows["command"]], dtype=np.int64)
    commanded = np.array([r[1] for r in rows["command"]], dtype=float)
    n = len(command_ns)
    if period_s is None:
        if n < 2:
            raise DatasetError(f"{bag}: one command only: give the frame period (--period-s)")
        period_s = float(np.median(np.diff(command_ns))) / 1e9
    period_ns = round(period_s * 1e9)
    end_ns = command_ns + period_ns
    end_ns[:-1] = np.minimum(end_ns[:-1], command_ns[1:])
    measured = _last_in_frames(rows["state"], command_ns, end_ns, N_CHANNELS)
    pose = _last_in_frames(rows["pose"], command_ns, end_ns, 7, valid=_valid_poses)
    valid = np.isfinite(pose[:, 0])
    metadata = BagMetadata.read(bag) if (bag / METADATA_FILE).is_file() else BagMetadata()
    arm = _bag_arm(bag, custom_json(metadata.custom_data, ARM_CONFIG_KEY, str(bag)))
    lost = custom_json(metadata.custom_data, LOST_MESSAGES_KEY, str(bag))
    return Dataset(
        time_s=command_ns / 1e9,
        commanded_kpa=commanded,
        measured_kpa=measured,
        tip_position_m=pose[:, :3],
        tip_orientation_xyzw=pose[:, 3:],
        valid=valid,
        episode=np.full(n, episode),
        provenance={
            "bag": str(bag),
            "episode": episode,
            "frames": n,
            "valid": int(valid.sum()),
            "messages": {role: len(r) for role, r in rows.items()},
            "period_s": period_s,
            "lost_messages": lost,
        },
        arm_config=arm,
    )


def _bag_arm(bag: Path, record: dict[str, Any]) -> dict[str, Any]:
    """The arm record of a bag's custom_data ({} if none), checked and upgraded."""
    if not record:
        return {}
    try:
        description_of(record, str(bag))
    except ConfigError as error:
        raise DatasetError(str(error)) from None
    return upgrade_record(record)


def _header_and_doubles(
    data: bytes, bag: Path, start: int, stop: int
) -> tuple[int, tuple[float, ...]]:
    """Return the header stamp (ns) and float64 fields ``start:stop`` after the header.

    ``PressureCommand``, ``ValveState`` and ``PoseStamped`` all begin with a
    ``std_msgs/Header`` followed by float64s, so reading the CDR bytes directly gives
    those numbers without deserializing each message.
    """
    try:
        endian = "<" if data[1] == 1 else ">"
        sec, nanosec, length = struct.unpack_from(endian + "iII", data, 4)
        body = 12 + length  # CDR offsets count from after the 4-byte encapsulation
        body += -body % 8
        values = struct.unpack_from(f"{endian}{stop}d", data, 4 + body)
    except (struct.error, IndexError) as error:
        raise DatasetError(f"{bag}: a message too short for its type: {error}") from error
    return sec * 1_000_000_000 + nanosec, values[start:]


def _valid_poses(values: np.ndarray) -> np.ndarray:
    """Which rows are usable mocap poses: finite, with a non-zero quaternion."""
    finite = np.isfinite(values).all(axis=1)
    return finite & (np.linalg.norm(np.nan_to_num(values[:, 3:]), axis=1) > 1e-6)


def _last_in_frames(
    rows: list[tuple[int, tuple[float, ...]]],
    start_ns: np.ndarray,
    end_ns: np.ndarray,
    width: int,
    valid: Any = None,
) -> np.ndarray:
    """``last_in_frames`` over decoded (stamp, values) rows; ``valid`` drops rows it rejects."""
    if not rows:
        return np.full((len(start_ns), width), np.nan)
    stamps = np.fromiter((r[0] for r in rows), dtype=np.int64, count=len(rows))
    values = np.array([r[1] for r in rows], dtype=float)
    if valid is not None:
        keep = valid(values)
        stamps, values = stamps[keep], values[keep]
    return last_in_frames(stamps, values.reshape(-1, width), start_ns, end_ns)


def last_in_frames(
    stamps_ns: np.ndarray, values: np.ndarray, start_ns: np.ndarray, end_ns: np.ndarray
) -> np.ndarray:
    """For each frame ``(start, end]``, the row of ``values`` stamped last in it (else NaN).

    The alignment rule of datasets, and of tracking scores: what was measured at the end
    of the period a command had. ``values`` is (rows, width); stamps need no order.
    """
    out = np.full((len(start_ns), values.shape[1]), np.nan)
    if len(stamps_ns) == 0:
        return out
    order = np.argsort(stamps_ns, kind="stable")
    stamps, values = np.asarray(stamps_ns)[order], values[order]
    last = np.searchsorted(stamps, end_ns, side="right") - 1
    hit = (last >= 0) & (stamps[np.maximum(last, 0)] > start_ns)
    out[hit] = values[last[hit]]
    return out


@command_main("softarm_dataset")
def main(argv: list[str] | None = None) -> int:
    """Console script ``softarm_dataset BAG... -o FILE``: bags into a training dataset."""
    parser = argparse.ArgumentParser(
        prog="softarm_dataset",
        description="Turn recorded bags into a training dataset (one row per frame).",
    )
    parser.add_argument("bags", nargs="+", type=Path, help="bag directories (one episode each)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="dataset file (.npz)")
    parser.add_argument("--namespace", default="/softarm", help="namespace of the topics")
    parser.add_argument("--period-s", type=float, default=None, help="frame period, s")
    parser.add_argument(
        "--arm",
        default=None,
        help="arm description (or record .json) to check the bags' recorded arm against",
    )
    args = parser.parse_args(argv)
    output = args.output if args.output.suffix == ".npz" else Path(f"{args.output}.npz")
    check_output(output, [*args.bags, *([Path(args.arm)] if args.arm else [])])
    check_period(args.period_s)
    arm = load_arm(args.arm) if args.arm is not None else None
    dataset = from_bags(args.bags, namespace=args.namespace, period_s=args.period_s, arm=arm)
    path = dataset.save(args.output)
    print(f"wrote {path}")
    print(dataset.summary())
    return 0
