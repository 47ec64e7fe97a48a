"""The training dataset: one row per 3-s frame, from bags or from the simulator.

A ``Dataset`` holds numpy arrays with one row per frame: ``time_s`` (when the
frame's command was applied), ``commanded_kpa`` and ``measured_kpa`` (N, 6),
``tip_position_m`` (N, 3) and ``tip_orientation_xyzw`` (N, 4) at the end of the
frame, ``valid`` (False where the frame did not happen: ``softarm_ik.data.validity``),
``reason`` (why not, "" where valid) and ``episode`` (one per bag or simulated run:
sequence models must not run across a boundary). ``provenance``
says where the rows came from and ``arm_config`` which arm (with its
``fingerprint``), so a model trained on it can refuse another arm. When the bags hold
the base body (``bodies/arm_base``), ``base_reference`` is the campaign's mean base
orientation: the forearm posture the model will know (``softarm_ik.control.posture``).

A message too short for its type is dropped, as the collector dropped it during the
campaign: counted per topic in the provenance (``malformed_messages``) and the summary,
warned of (``MalformedMessageWarning``), and its frames judged without it.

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
import warnings
import zipfile
from array import array
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from softarm_bag import (
    ARM_CONFIG_KEY,
    LOST_MESSAGES_KEY,
    METADATA_FILE,
    RECORDING_END_KEY,
    BagError,
    BagMetadata,
    RawMessage,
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
from softarm_common.cdr import CdrError, header_and_doubles, headers_and_doubles, valve_state
from softarm_common.channels import N_CHANNELS
from softarm_common.cli import command_main
from softarm_common.errors import ConfigError
from softarm_ik.control.posture import BaseReference, mean_quaternion
from softarm_ik.data.campaign import simulate_campaign
from softarm_ik.data.checks import (
    DatasetError,
    check_frames,
    check_output,
    check_period,
    check_values,
    custom_json,
)
from softarm_ik.data.validity import (
    REASONS,
    EndPose,
    FrameRules,
    ValveStates,
    in_stamp_order,
    judge,
)
from softarm_sim import SimulatorConfig

#: The alignment rule, recorded in every dataset's provenance.
ALIGNMENT_RULE = (
    "frame k = the k-th pressure_command (t_k = its header stamp); frame end "
    "e_k = min(t_k + period_s, t_(k+1)); measured_kpa = the last valve_state stamped in "
    "(t_k, e_k]; tip pose = the last valid tip_pose stamped in (t_k, e_k] (closest to "
    "e_k); no valid tip_pose: valid=False, pose NaN; a frame is valid only if it passes "
    "softarm_ik.data.validity (valves enabled and at the command in [t_k + settle_s, e_k), "
    "end pose fresh, stamps not collapsed) and the collector did not redo it; a message "
    "too short for its type is dropped (counted per topic), and the frame after a dropped "
    "pressure_command is invalid (command_dropped)"
)

#: Why a row is invalid that only a bag can tell, beside ``validity.REASONS``.
BAG_REASONS = {
    "command_dropped": "the pressure_command before it was dropped as malformed: a frame "
    "of the sequence is missing",
}
_DESCRIPTIONS = {**REASONS, **BAG_REASONS}


class MalformedMessageWarning(UserWarning):
    """A bag held messages too short for their type; they were dropped and counted."""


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
    #: Why each row is invalid (a key of ``validity.REASONS`` or ``BAG_REASONS``; "" where
    #: valid).
    reason: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(np.asarray(self.time_s))
        for name, (shape, dtype) in _ARRAYS.items():
            array = np.ascontiguousarray(getattr(self, name), dtype=dtype)
            if array.shape != (n, *shape):
                raise DatasetError(
                    f"dataset array {name!r} has shape {array.shape}, expected {(n, *shape)}"
                )
            setattr(self, name, array)
        if self.reason is None:
            self.reason = np.where(self.valid, "", "pose_missing")
        self.reason = np.asarray(self.reason, dtype=np.str_).reshape(-1)
        if self.reason.shape != (n,):
            raise DatasetError(
                f"dataset array 'reason' has shape {self.reason.shape}, expected {(n,)}"
            )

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
            reason=self.reason[rows],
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
                    reason=self.reason,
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
                reason = data["reason"] if "reason" in data.files else None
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
        return cls(**arrays, provenance=metadata["provenance"], arm_config=arm, reason=reason)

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
            reason=np.concatenate([d.reason for d in datasets]),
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
        reference = self.base_reference
        if reference is None:
            lines.append(
                f"base orientation: none recorded (no {BASE_TOPIC}): a controller judges the "
                "posture against the start of its run"
            )
        else:
            lines.append(
                f"base orientation: tilt {reference.tilt_deg:.1f} deg, mean of "
                f"{reference.samples} samples"
            )
        lines.extend(self.invalid_summary())
        for episode in self.provenance.get("episodes", []):
            if episode.get("recording_end"):
                lines.append(
                    f"{episode['bag']}: the recorder ended it: {episode['recording_end']}"
                )
            if episode.get("malformed_messages"):
                lines.append(f"{episode['bag']}: {_malformed_line(episode['malformed_messages'])}")
        return "\n".join(lines)

    @property
    def base_reference(self) -> BaseReference | None:
        """The campaign's mean base orientation (``bodies/arm_base``), None if not recorded.

        What the model's posture reference comes from; joined datasets join theirs.
        """
        return _base_reference(self.provenance)

    @property
    def campaign_noise_kpa(self) -> float | None:
        """The largest per-frame command noise its campaigns record, None if none does.

        Simulated campaigns and bags whose collector reports its schedule record it; the
        training commands' span tells noise from the campaign's draws by it.
        """
        known = [n for n in _noise_kpa(self.provenance) if n is not None]
        return max(known, default=None)

    def invalid_summary(self) -> list[str]:
        """One line per reason rows are invalid: count, first and last frame time."""
        lines = []
        for reason in sorted(set(self.reason.tolist()) - {""}):
            times = self.time_s[self.reason == reason]
            lines.append(
                f"invalid, {reason}: {len(times)} frames, {times.min():.1f} s to "
                f"{times.max():.1f} s ({_DESCRIPTIONS.get(reason, reason)})"
            )
        return lines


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
#: The collector's report (``std_msgs/String``, JSON), in the namespace of the topics.
REPORT_TOPIC = "campaign_report"
#: The base body's world pose (optional): the forearm posture of the campaign.
BASE_TOPIC = "bodies/arm_base"


def _base_reference(provenance: dict[str, Any]) -> BaseReference | None:
    """The base orientation a provenance records, joining those of a concat's parts."""
    if "concat" in provenance:
        parts = [_base_reference(p) for p in provenance["concat"]]
        known = [p for p in parts if p is not None]
        return BaseReference.combine(known) if known else None
    return BaseReference.from_meta(provenance.get("base_orientation"))


def _noise_kpa(provenance: dict[str, Any]) -> list[float | None]:
    """The ``collection.noise_kpa`` of each campaign a provenance holds (None: unrecorded)."""
    parts = provenance.get("concat") or provenance.get("episodes")  # joined, or bags
    if parts is not None:
        return [n for part in parts for n in _noise_kpa(part)]
    noise = (provenance.get("collection") or {}).get("noise_kpa")
    return [float(noise) if isinstance(noise, (int, float)) else None]


def from_bags(
    paths: Sequence[str | Path],
    *,
    namespace: str = "/softarm",
    period_s: float | None = None,
    arm: dict[str, Any] | None = None,
    rules: FrameRules | None = None,
) -> Dataset:
    """Make a dataset from recorded bags, one episode per bag, by ``ALIGNMENT_RULE``.

    Every frame is judged by ``rules`` (``softarm_ik.data.validity``; default thresholds
    when None): a frame that did not happen is ``valid=False`` with its ``reason``, and
    so is an attempt the collector's ``campaign_report`` says it redid.

    The topics are ``pressure_command``, ``valve_state`` and ``tip_pose`` under
    ``namespace``. ``period_s`` defaults to the median interval between commands.
    The arm is the one the bags record (``custom_data`` ``softarm_arm_config``, written
    by the recorder); every bag must record the same arm. ``arm`` (a record,
    ``softarm_common.arm.load_arm``) is only checked against it. Raises
    ``DatasetError`` naming the bag and the problem: truncated, not a bag, a topic
    missing or of the wrong type, no arm or another arm.

    A message too short for its type is no evidence, as it was none to the collector: it
    is dropped, counted per topic in the bag's provenance (``malformed_messages``) and
    the summary, and warned of (``MalformedMessageWarning``, one per bag). A topic with
    no usable message left is an error naming the bag, the topic and the first one's
    log time.
    """
    if not paths:
        raise DatasetError("from_bags needs at least one bag")
    period_s = check_period(period_s)
    topics = {role: f"{namespace.rstrip('/')}/{name}" for role, name in _TOPIC_NAMES.items()}
    rules = rules or FrameRules()
    parts = [_episode(Path(p), i, topics, period_s, rules) for i, p in enumerate(paths)]
    for part in parts:
        malformed = part.provenance["malformed_messages"]
        if malformed:
            warnings.warn(
                f"{part.provenance['bag']}: {_malformed_line(malformed)}; the frames were "
                "judged without them",
                MalformedMessageWarning,
                stacklevel=2,
            )
    _join_runs(parts)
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
    references = [p.base_reference for p in parts if p.base_reference is not None]
    arrays = {name: np.concatenate([getattr(p, name) for p in parts]) for name in _ARRAYS}
    return Dataset(
        **arrays,
        reason=np.concatenate([p.reason for p in parts]),
        provenance={
            "source": "bags",
            "bags": [str(Path(p).resolve()) for p in paths],
            "topics": topics,
            "episodes": [p.provenance for p in parts],
            "alignment_rule": ALIGNMENT_RULE,
            "frame_rules": asdict(rules),
            "base_orientation": (
                BaseReference.combine(references).to_meta() if references else None
            ),
            "created": _now(),
        },
        arm_config=dict(first.arm_config),
    )


def _episode(
    bag: Path, episode: int, topics: dict[str, str], period_s: float | None, rules: FrameRules
) -> Dataset:
    """One bag's frames (a dataset of one episode).

    Two passes: the first reads everything but the poses and fixes the frames, the
    second streams the poses into each frame's end pose, so a ten-hour bag's millions
    of poses are never held at once. The base poses (as many) are summed into their
    mean orientation a batch at a time in the first pass (``_BaseOrientations``).

    A message too short for its type is dropped and counted (``_Dropped``): a dropped
    state or pose leaves its frame to be judged without it, and the frame after a
    dropped command is ``command_dropped`` (a frame of the sequence is missing).
    """
    wanted = {topic: role for role, topic in topics.items() if role != "pose"}
    prefix = topics["command"].rsplit("/", 1)[0] + "/"
    wanted[prefix + REPORT_TOPIC] = "report"
    wanted[prefix + BASE_TOPIC] = "base"
    base, base_batch = _BaseOrientations(), _Batch(prefix + BASE_TOPIC)
    rows = {"command": _Rows(6), "state": _Rows(12)}
    enabled, status = array("b"), array("q")
    report: dict[str, Any] = {}
    dropped = _Dropped()
    after_dropped: set[int] = set()  # rows whose command follows a dropped one
    try:
        for message in read_messages(bag, wanted, strict=True):
            role = wanted[message.topic]
            if role == "report":
                report = _campaign_report(message.data, bag) or report
                continue
            if role == "base":
                if message.msgtype == TOPIC_TYPES["pose"] and base_batch.add(message):
                    base.add(base_batch.decode(7, dropped)[1])
                continue
            _check_type(message, role, bag)
            try:
                if role == "state":
                    state = valve_state(message.data)
                    rows["state"].add(state.stamp_ns, state.commanded_kpa + state.measured_kpa)
                    enabled.append(state.enabled)
                    status.append(state.status)
                else:
                    rows["command"].add(*header_and_doubles(message.data, rows["command"].width))
            except CdrError as error:
                dropped.add(message.topic, message.log_time_ns, error)
                if role == "command":
                    after_dropped.add(len(rows["command"]))
        base.add(base_batch.decode(7, dropped)[1])
        if not rows["command"]:
            raise _no_messages(bag, "command", topics, dropped)
        command_ns = rows["command"].stamps_ns()
        commanded = rows["command"].values()
        n = len(command_ns)
        if period_s is None:
            if n < 2:
                raise DatasetError(f"{bag}: one command only: give the frame period (--period-s)")
            period_s = float(np.median(np.diff(command_ns))) / 1e9
        period_ns = round(period_s * 1e9)
        end_ns = command_ns + period_ns
        end_ns[:-1] = np.minimum(end_ns[:-1], command_ns[1:])
        poses, pose_count = _end_poses(bag, topics["pose"], end_ns, dropped)
    except BagError as error:
        raise DatasetError(f"{bag}: {error}") from error
    if not pose_count:
        raise _no_messages(bag, "pose", topics, dropped)
    state_ns, state = rows["state"].stamps_ns(), rows["state"].values()
    states = ValveStates.from_arrays(
        state_ns,
        np.frombuffer(enabled, dtype=np.int8).astype(bool),
        np.frombuffer(status, dtype=np.int64),
        state[:, :N_CHANNELS],
        state[:, N_CHANNELS:],
    )
    measured = last_in_frames(state_ns, state[:, N_CHANNELS:], command_ns, end_ns)
    end_stamp, shared, pose = poses.of_frames(command_ns, end_ns)
    end_poses = [
        None if shared[k] == 0 else EndPose(int(end_stamp[k]), int(shared[k])) for k in range(n)
    ]
    reason, redone = _frame_reasons(
        rules,
        states=states,
        end_poses=end_poses,
        command_ns=command_ns,
        commanded=commanded,
        end_ns=end_ns,
        period_ns=period_ns,
        report=report,
    )
    follows = np.zeros(n, dtype=bool)
    follows[[k for k in after_dropped if k < n]] = True
    reason = np.where(follows & (reason == ""), "command_dropped", reason)
    valid = reason == ""
    metadata = BagMetadata.read(bag) if (bag / METADATA_FILE).is_file() else BagMetadata()
    arm = _bag_arm(bag, custom_json(metadata.custom_data, ARM_CONFIG_KEY, str(bag)))
    lost = custom_json(metadata.custom_data, LOST_MESSAGES_KEY, str(bag))
    reference = base.reference()
    return Dataset(
        time_s=command_ns / 1e9,
        commanded_kpa=commanded,
        measured_kpa=measured,
        tip_position_m=pose[:, :3],
        tip_orientation_xyzw=pose[:, 3:],
        valid=valid,
        reason=reason,
        episode=np.full(n, episode),
        provenance={
            "bag": str(bag),
            "episode": episode,
            "frames": n,
            "valid": int(valid.sum()),
            "invalid": _by_reason(reason, command_ns),
            "redone_by_collector": int(redone.sum()),
            "unexplained_invalid": int((~valid & ~redone).sum()),
            "campaign_report": report,
            # The schedule its collector reported ({} from collectors that did not).
            "collection": report.get("collection") or {},
            "messages": {"command": n, "state": len(state_ns), "pose": pose_count},
            "period_s": period_s,
            "lost_messages": lost,
            "recording_end": metadata.custom_data.get(RECORDING_END_KEY, ""),
            "base_orientation": None if reference is None else reference.to_meta(),
            "malformed_messages": dropped.topics,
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


def _frame_reasons(
    rules: FrameRules,
    *,
    states: ValveStates,
    end_poses: list[EndPose | None],
    command_ns: np.ndarray,
    commanded: np.ndarray,
    end_ns: np.ndarray,
    period_ns: int,
    report: dict[str, Any],
) -> tuple[np.ndarray, np.ndarray]:
    """Each frame's reason ("" where it happened), and which ones the collector redid."""
    reasons = []
    for k in range(len(command_ns)):
        verdict = judge(
            rules,
            start_ns=int(command_ns[k]),
            end_ns=int(end_ns[k]),
            period_ns=period_ns,
            command_kpa=commanded[k],
            states=states,
            end_pose=end_poses[k],
        )
        reasons.append("" if verdict is None else verdict.reason)
    reason = np.array(reasons, dtype=np.str_).reshape(-1)
    redone = np.isin(command_ns, np.array(sorted(_failed(report)), dtype=np.int64))
    reason = np.where(redone & (reason == ""), "redone", reason)
    return reason, redone


def _by_reason(reason: np.ndarray, command_ns: np.ndarray) -> dict[str, dict[str, float]]:
    """Invalid frames per reason: how many, and the first and last one's time (s)."""
    out = {}
    for key in sorted(set(reason.tolist()) - {""}):
        times = command_ns[reason == key] / 1e9
        out[key] = {
            "frames": len(times),
            "first_s": float(times.min()),
            "last_s": float(times.max()),
        }
    return out


def _failed(report: dict[str, Any]) -> set[int]:
    """The command stamps (ns) of the attempts a campaign report says failed."""
    return {int(f["command_stamp_ns"]) for f in report.get("failed", [])}


#: How near a frame's time must be to a failed attempt's command stamp to be it, ns: the
#: times are float seconds, about 240 ns coarse at the epoch's wall-clock stamps.
_STAMP_MATCH_NS = 10_000


def _join_runs(parts: list[Dataset]) -> None:
    """Apply to each episode the failures its collector run reported in its other bags.

    A run whose recorder was replaced mid-campaign writes a bag per recorder. An attempt
    the collector judged ``not_recorded`` after the first bag ended is named only in a
    later bag's report, though the first may hold it whole: without this it would be a
    valid row of the first bag and again, redone, of the next.
    """
    by_run: dict[str, set[int]] = {}
    for part in parts:
        report = part.provenance["campaign_report"]
        if report.get("run"):
            by_run.setdefault(report["run"], set()).update(_failed(report))
    for part in parts:
        report = part.provenance["campaign_report"]
        elsewhere = by_run.get(report.get("run"), set()) - _failed(report)
        if not elsewhere:
            continue
        command_ns = part.time_s * 1e9
        stamps = np.array(sorted(elsewhere), dtype=float)
        redone = (np.abs(command_ns[:, None] - stamps[None, :]) < _STAMP_MATCH_NS).any(axis=1)
        explained = redone & ~part.valid  # invalid by a rule, and redone: not unexplained
        part.reason = np.where(redone & part.valid, "redone", part.reason)
        part.valid = part.reason == ""
        provenance = part.provenance
        provenance["valid"] = int(part.valid.sum())
        provenance["invalid"] = _by_reason(part.reason, command_ns.astype(np.int64))
        provenance["redone_by_collector"] += int(redone.sum())
        provenance["unexplained_invalid"] -= int(explained.sum())


def _campaign_report(data: bytes, bag: Path) -> dict[str, Any]:
    """The JSON of a ``campaign_report`` (``std_msgs/String``); {} if it is not JSON."""
    try:
        endian = "<" if data[1] == 1 else ">"
        (length,) = struct.unpack_from(endian + "I", data, 4)
        text = data[8 : 8 + length].rstrip(b"\x00").decode()
        report = json.loads(text)
    except (struct.error, IndexError, UnicodeDecodeError, ValueError):
        return {}
    return report if isinstance(report, dict) else {}


def _check_type(message: RawMessage, role: str, bag: Path) -> None:
    """Raise unless ``message`` is of the type its role's topic must carry."""
    if message.msgtype != TOPIC_TYPES[role]:
        raise DatasetError(
            f"{bag}: topic {message.topic} is {message.msgtype or 'untyped'}, "
            f"expected {TOPIC_TYPES[role]} (its first message at {_log_time(message.log_time_ns)})"
        )


def _no_messages(
    bag: Path, role: str, topics: dict[str, str], dropped: _Dropped | None = None
) -> DatasetError:
    """The error of a bag with no usable message on a role's topic: all malformed, or none."""
    topic = topics[role]
    malformed = dropped.topics.get(topic) if dropped is not None else None
    if malformed:
        return DatasetError(
            f"{bag}: no usable {TOPIC_TYPES[role]} message on {topic}: all "
            f"{malformed['messages']} are too short for their type, the first at "
            f"{_log_time(malformed['first_log_time_ns'])} ({malformed['first_error']})"
        )
    seen = bag_topics(bag)
    return DatasetError(
        f"{bag}: no {TOPIC_TYPES[role]} messages on {topic}; the bag has "
        + (", ".join(f"{t} ({m})" for t, m in sorted(seen.items())) or "no messages")
    )


def _log_time(log_time_ns: int) -> str:
    """A message's log time (the recorder's clock) as a message names it."""
    return f"log time {log_time_ns / 1e9:.3f} s"


class _Dropped:
    """Messages dropped as too short for their type: per topic, how many and the first.

    ``topics`` is the provenance's ``malformed_messages``: ``{topic: {"messages": n,
    "first_log_time_ns": t, "first_error": text}}`` (the first by log time).
    """

    def __init__(self) -> None:
        self.topics: dict[str, dict[str, Any]] = {}

    def add(self, topic: str, log_time_ns: int, error: CdrError) -> None:
        """Count one dropped message of ``topic``."""
        entry = self.topics.setdefault(
            topic, {"messages": 0, "first_log_time_ns": int(log_time_ns), "first_error": ""}
        )
        entry["messages"] += 1
        if log_time_ns <= entry["first_log_time_ns"]:
            entry["first_log_time_ns"] = int(log_time_ns)
            entry["first_error"] = str(error)


def _malformed_line(malformed: dict[str, dict[str, Any]]) -> str:
    """One line of what a bag's ``malformed_messages`` says: per topic, how many and when."""
    return "dropped messages too short for their type: " + ", ".join(
        f"{topic} {entry['messages']} (the first at {_log_time(entry['first_log_time_ns'])})"
        for topic, entry in sorted(malformed.items())
    )


#: Messages (poses) decoded at a time: in the second pass over a bag, and the base poses.
_POSE_BATCH = 1 << 16


class _Batch:
    """Messages of one topic gathered to be decoded at once: their bytes and log times."""

    def __init__(self, topic: str) -> None:
        self.topic = topic
        self._data: list[bytes] = []
        self._log_ns = array("q")

    def add(self, message: RawMessage) -> bool:
        """Add ``message``; return whether the batch is full (time to ``decode``)."""
        self._data.append(message.data)
        self._log_ns.append(message.log_time_ns)
        return len(self._data) >= _POSE_BATCH

    def decode(self, count: int, dropped: _Dropped) -> tuple[np.ndarray, np.ndarray]:
        """Stamps (n,) and the first ``count`` float64s (n, count) of the batch; empty it.

        A message too short for its type is left out and counted in ``dropped``.
        """
        data, log_ns = self._data, self._log_ns
        self._data, self._log_ns = [], array("q")
        try:
            return headers_and_doubles(data, count)
        except CdrError:
            pass  # one or more malformed: read them one at a time to find which
        stamps, values = np.empty(len(data), dtype=np.int64), np.empty((len(data), count))
        usable = np.ones(len(data), dtype=bool)
        for i, message in enumerate(data):
            try:
                stamps[i], values[i] = header_and_doubles(message, count)
            except CdrError as error:
                usable[i] = False
                dropped.add(self.topic, log_ns[i], error)
        return stamps[usable], values[usable]


class _BaseOrientations:
    """The base body's mean orientation, summed a batch of poses at a time.

    ``mean_quaternion`` needs only the 4x4 ``sum q q^T`` of the unit quaternions, and
    ``BaseReference`` their count: held as those, the real arm's 14 million base poses
    (360 Hz for ten hours, some 0.9 GB as rows) take a few hundred bytes.
    """

    def __init__(self) -> None:
        self.scatter = np.zeros((4, 4))
        self.samples = 0

    def add(self, poses: np.ndarray) -> None:
        """Add the usable rows (``_valid_poses``) of ``poses`` (rows, 7: xyz, then xyzw)."""
        q = poses[_valid_poses(poses), 3:]
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        self.scatter += q.T @ q
        self.samples += len(q)

    def reference(self) -> BaseReference | None:
        """``BaseReference.from_samples`` of every usable pose added; None if there was none."""
        if not self.samples:
            return None
        # The scatter's eigenvectors weighted by their eigenvalues have the same scatter, so
        # mean_quaternion of them is the mean of every sample, by its rule (kept in one place).
        weights, vectors = np.linalg.eigh(self.scatter)
        return BaseReference(tuple(mean_quaternion(vectors.T, weights).tolist()), self.samples)


def _end_poses(
    bag: Path, topic: str, end_ns: np.ndarray, dropped: _Dropped
) -> tuple[_LastRows, int]:
    """Each frame end's last valid pose, from the poses on ``topic``; and how many there were.

    Poses too short for their type are counted in ``dropped``, not in the count.
    """
    last, batch, count = _LastRows(end_ns, 7), _Batch(topic), 0
    for message in read_messages(bag, [topic], strict=True):
        _check_type(message, "pose", bag)
        if batch.add(message):
            count += last.add_valid_poses(*batch.decode(7, dropped))
    return last, count + last.add_valid_poses(*batch.decode(7, dropped))


class _LastRows:
    """For each frame end, the row stamped last at or before it, fed a batch at a time.

    The alignment rule (``last_in_frames``; of rows sharing a stamp, the one read last)
    without holding every row: per distinct end it keeps the latest stamp so far, how
    many rows carry it, and that row.
    """

    def __init__(self, end_ns: np.ndarray, width: int) -> None:
        self._ends = np.unique(end_ns)
        self._stamp = np.zeros(len(self._ends), dtype=np.int64)
        self._shared = np.zeros(len(self._ends), dtype=np.int64)
        self._values = np.full((len(self._ends), width), np.nan)

    def add_valid_poses(self, stamps_ns: np.ndarray, values: np.ndarray) -> int:
        """Add the usable ones (``_valid_poses``) of poses (n, 7); return how many there were."""
        usable = _valid_poses(values)
        self.add(stamps_ns[usable], values[usable])
        return len(stamps_ns)

    def add(self, stamps_ns: np.ndarray, values: np.ndarray) -> None:
        """Add rows read after every row added before."""
        if not len(stamps_ns):
            return
        order = in_stamp_order(stamps_ns)
        stamps, values = stamps_ns[order], values[order]
        last = np.searchsorted(stamps, self._ends, side="right") - 1
        ends = np.flatnonzero(last >= 0)
        last = last[ends]
        found = stamps[last]
        count = last + 1 - np.searchsorted(stamps, found, side="left")
        held, empty = self._stamp[ends], self._shared[ends] == 0
        newer, same = empty | (found > held), ~empty & (found == held)
        self._shared[ends[newer]] = count[newer]
        self._shared[ends[same]] += count[same]
        take = newer | same
        self._stamp[ends[take]] = found[take]
        self._values[ends[take]] = values[last[take]]

    def of_frames(
        self, start_ns: np.ndarray, end_ns: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per frame: the last stamp at or before its end, its share count, and its row.

        The count is how many rows carry that stamp (0: no row at all); the row is NaN
        unless the stamp lies in the frame's ``(start, end]``.
        """
        at = np.searchsorted(self._ends, end_ns)
        rows = self._values[at]
        rows[self._stamp[at] <= start_ns] = np.nan
        return self._stamp[at], self._shared[at], rows


class _Rows:
    """Stamped rows of ``width`` doubles, kept as flat machine arrays while a bag is read.

    A ten-hour campaign holds some 2 million valve states (50 Hz): as Python tuples that
    is about half a kilobyte each, here 104 bytes.
    """

    def __init__(self, width: int) -> None:
        self.width = width
        self._stamps = array("q")
        self._values = array("d")

    def add(self, stamp_ns: int, values: tuple[float, ...]) -> None:
        """Append one row."""
        self._stamps.append(stamp_ns)
        self._values.extend(values)

    def __len__(self) -> int:
        return len(self._stamps)

    def stamps_ns(self) -> np.ndarray:
        """The stamps, ns, in the order read (a view: no row can be added after)."""
        return np.frombuffer(self._stamps, dtype=np.int64)

    def values(self) -> np.ndarray:
        """The rows, (rows, width) (a view: no row can be added after)."""
        return np.frombuffer(self._values, dtype=np.float64).reshape(-1, self.width)


def _valid_poses(values: np.ndarray) -> np.ndarray:
    """Which rows are usable mocap poses: finite, with a non-zero quaternion."""
    finite = np.isfinite(values).all(axis=1)
    return finite & (np.linalg.norm(np.nan_to_num(values[:, 3:]), axis=1) > 1e-6)


def last_in_frames(
    stamps_ns: np.ndarray, values: np.ndarray, start_ns: np.ndarray, end_ns: np.ndarray
) -> np.ndarray:
    """For each frame ``(start, end]``, the row of ``values`` stamped last in it (else NaN).

    The alignment rule of datasets, and of tracking scores: what was measured at the end
    of the period a command had. ``values`` is (rows, width); stamps need no order.
    """
    last = _LastRows(np.asarray(end_ns), values.shape[1])
    last.add(np.asarray(stamps_ns, dtype=np.int64), np.asarray(values, dtype=float))
    return last.of_frames(np.asarray(start_ns), np.asarray(end_ns))[2]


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
    rules = FrameRules()
    parser.add_argument(
        "--settle-s",
        type=float,
        default=rules.settle_s,
        help="valves checked from this long after each command to the frame's end, s",
    )
    parser.add_argument(
        "--tolerance-kpa",
        type=float,
        default=rules.tolerance_kpa,
        help="largest applied-vs-commanded and measured-vs-applied pressure error, kPa",
    )
    parser.add_argument(
        "--max-pose-age-s",
        type=float,
        default=rules.max_pose_age_s,
        help="oldest a frame's end pose may be at the frame's end, s",
    )
    parser.add_argument(
        "--max-invalid",
        type=float,
        default=0.05,
        metavar="FRACTION",
        help="fail when more than this fraction of frames is invalid (not counting attempts "
        "the collector redid)",
    )
    parser.add_argument(
        "--allow-invalid", action="store_true", help="write the dataset however many are invalid"
    )
    args = parser.parse_args(argv)
    output = args.output if args.output.suffix == ".npz" else Path(f"{args.output}.npz")
    check_output(output, [*args.bags, *([Path(args.arm)] if args.arm else [])])
    check_period(args.period_s)
    arm = load_arm(args.arm) if args.arm is not None else None
    rules = FrameRules(
        settle_s=args.settle_s,
        tolerance_kpa=args.tolerance_kpa,
        max_pose_age_s=args.max_pose_age_s,
    )
    dataset = from_bags(
        args.bags, namespace=args.namespace, period_s=args.period_s, arm=arm, rules=rules
    )
    episodes = dataset.provenance["episodes"]
    unexplained = sum(e["unexplained_invalid"] for e in episodes)
    counted = len(dataset) - sum(e["redone_by_collector"] for e in episodes)
    fraction = unexplained / counted if counted else 0.0
    print(dataset.summary())
    if fraction > args.max_invalid and not args.allow_invalid:
        raise DatasetError(
            f"{unexplained} of {counted} frames ({100 * fraction:.1f} %) did not happen, more "
            f"than --max-invalid {args.max_invalid:g} (reasons above); not written: pass "
            "--allow-invalid to write it anyway"
        )
    path = dataset.save(args.output)
    print(f"wrote {path}")
    return 0
