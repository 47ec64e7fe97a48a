"""What is in a rosbag2 MCAP bag, read without ROS: ``softarm bag info`` (``softarm_tools``).

A bag is a directory (``metadata.yaml`` plus its ``.mcap`` files) or one lone
``.mcap`` file. Counts, topics and QoS come from ``metadata.yaml``
(``BagMetadata``), or from the MCAP summary for a lone file; each topic's first and
last message time (for its rate) comes from the MCAP message indexes
(``mcapindex.read_indexed``, which also checks every file: a truncated or foreign
file is reported by name with what is wrong with it), so no message data is read.
A bag is exactly the files its metadata lists (a stray ``.mcap`` is an error naming
it); its version must be one this code reads; message counts come from each file's
own summary, and where ``metadata.yaml`` says otherwise a warning says so.
``check_bag`` (``--check``) reads every chunk and checks its CRC. No rclpy in this
module.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from softarm_bag import LOST_MESSAGES_KEY, METADATA_FILE, BagError, BagMetadata
from softarm_bag.mcapindex import IndexedFile, merge_spans, read_indexed
from softarm_bag.mcapscan import McapScan
from softarm_bag.reader import bag_files
from softarm_common.qos import QosError, QosSpec, parse_offered_qos

_NS_PER_S = 1_000_000_000


@dataclass
class TopicSummary:
    """One recorded topic."""

    name: str
    type: str
    serialization: str
    count: int
    offered_qos: list[QosSpec]
    first_ns: int | None = None
    last_ns: int | None = None

    def rate_hz(self, bag_duration_ns: int) -> float | None:
        """Messages per second between this topic's first and last message.

        Falls back to count over the bag's duration when the per-topic span is
        not known (a file without message indexes); None for a single message.
        """
        if self.first_ns is not None and self.last_ns is not None and self.count >= 2:
            span = self.last_ns - self.first_ns
            return (self.count - 1) * _NS_PER_S / span if span > 0 else None
        if bag_duration_ns > 0 and self.count >= 2:
            return self.count * _NS_PER_S / bag_duration_ns
        return None


@dataclass
class FileSummary:
    """One storage file of the bag."""

    path: Path
    size: int
    message_count: int


@dataclass
class BagInfo:
    """Everything ``bag info`` prints."""

    path: Path
    storage: str
    version: int | None
    ros_distro: str | None
    start_ns: int
    end_ns: int
    message_count: int
    compression: str
    files: list[FileSummary]
    topics: list[TopicSummary]
    custom_data: dict[str, str] = field(default_factory=dict)
    #: Where the bag's metadata disagrees with its files (the files are shown).
    warnings: list[str] = field(default_factory=list)

    @property
    def duration_ns(self) -> int:
        """Time from the first message to the last."""
        return max(0, self.end_ns - self.start_ns)

    @property
    def size(self) -> int:
        """Bytes on disk of all files."""
        return sum(f.size for f in self.files)

    @property
    def lost(self) -> dict[str, int] | None:
        """Our recorder's per-topic loss counts, or None if the bag does not record them."""
        text = self.custom_data.get(LOST_MESSAGES_KEY)
        if text is None:
            return None
        try:
            counts = json.loads(text)
            return {str(k): int(v) for k, v in counts.items()}
        except (ValueError, TypeError, AttributeError):
            raise BagError(
                f"{self.path}: custom_data {LOST_MESSAGES_KEY} is {text!r}, "
                "expected a JSON object mapping topic to count"
            ) from None

    def topic(self, name: str) -> TopicSummary:
        """The topic called ``name``."""
        for topic in self.topics:
            if topic.name == name:
                return topic
        raise BagError(f"{self.path}: no topic {name}; it has {', '.join(self.topic_names())}")

    def topic_names(self) -> list[str]:
        """Names of the recorded topics."""
        return [t.name for t in self.topics]


# ---------------------------------------------------------------------------------
# Reading


def _compression(files: Iterable[IndexedFile]) -> str:
    kinds = sorted(set().union(*(f.compressions for f in files)) - {""})
    return ", ".join(f"{kind} (chunk)" for kind in kinds) if kinds else "none"


def _yaml(path: Path, text: str) -> Any:
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise BagError(f"{path}: not valid YAML: {error}") from None


def _from_directory(bag: Path) -> BagInfo:
    meta_path = bag / METADATA_FILE
    if not meta_path.is_file():
        found = sorted(p.name for p in bag.glob("*.mcap"))
        hint = (
            f"; it holds {', '.join(found)}: read one with 'softarm bag info {bag / found[0]}' "
            "or recover the bag (bag_recover)"
            if found
            else "; it holds no .mcap file either"
        )
        raise BagError(f"{bag}: no {METADATA_FILE}, so not a finished rosbag2 bag{hint}")
    meta = BagMetadata.read(bag)  # refuses another storage or an unknown version
    paths = meta.file_paths(bag)  # exactly the files listed: no stray, nothing outside
    fmt, mode = meta.compression_format, meta.compression_mode
    mcaps = [read_indexed(path) for path in paths] if mode != "file" else []
    spans: dict[str, tuple[int, int]] = {}
    for mcap in mcaps:
        for topic, (low, high) in mcap.spans.items():
            merge_spans(spans, topic, (low, high))
    counts, warnings = _checked_counts(meta, paths, mcaps)
    files = [
        FileSummary(path, path.stat().st_size, count)
        for path, count in zip(paths, counts["files"], strict=True)
    ]
    topics = []
    for name, topic in meta.topics.items():
        try:
            qos = parse_offered_qos(topic.offered_qos, f"{meta_path}: topic {name}")
        except QosError as error:
            raise BagError(str(error)) from None
        first, last = spans.get(name, (None, None))
        topics.append(
            TopicSummary(
                name=name,
                type=topic.msgtype,
                serialization=topic.serialization_format,
                count=counts["topics"].get(name, 0),
                offered_qos=qos,
                first_ns=first,
                last_ns=last,
            )
        )
    if mcaps:
        starts = [m.summary.statistics.message_start_time for m in mcaps if _count(m)]
        ends = [m.summary.statistics.message_end_time for m in mcaps if _count(m)]
        start_ns, end_ns = (min(starts), max(ends)) if starts else (0, 0)
    else:
        start_ns, end_ns = meta.start_ns, meta.end_ns
    return BagInfo(
        path=bag,
        storage=meta.storage_identifier,
        version=meta.version,
        ros_distro=meta.ros_distro,
        start_ns=start_ns,
        end_ns=end_ns,
        message_count=sum(counts["files"]),
        compression=f"{fmt} ({mode})" if mode and fmt else _compression(mcaps),
        files=files,
        topics=topics,
        custom_data=dict(meta.custom_data),
        warnings=warnings,
    )


def _count(mcap: IndexedFile) -> int:
    stats = mcap.summary.statistics
    assert stats is not None  # read_indexed refuses a file without statistics
    return int(stats.message_count)


def _checked_counts(
    meta: BagMetadata, paths: list[Path], mcaps: list[IndexedFile]
) -> tuple[dict[str, Any], list[str]]:
    """Per-file and per-topic counts from the files' summaries, and where metadata differs.

    The summaries win: they count what is there; each disagreement of
    ``metadata.yaml`` is a warning.

    With whole-file compression the files are not read, so ``metadata.yaml``'s
    counts are all there is.
    """
    listed_files = [f.message_count for f in meta.files]
    if not mcaps:
        return {"files": listed_files, "topics": dict(meta.counts)}, []
    warnings = []
    file_counts = [_count(m) for m in mcaps]
    for path, listed, found in zip(paths, listed_files, file_counts, strict=True):
        if listed != found:
            warnings.append(
                f"{METADATA_FILE} says {path.name} holds {listed} messages, its summary "
                f"{found}: showing the summary's"
            )
    topic_counts: dict[str, int] = {}
    for mcap in mcaps:
        stats = mcap.summary.statistics
        assert stats is not None
        for cid, channel in mcap.summary.channels.items():
            count = stats.channel_message_counts.get(cid, 0)
            topic_counts[channel.topic] = topic_counts.get(channel.topic, 0) + count
    for name in sorted(set(meta.counts) | set(topic_counts)):
        listed, found = meta.counts.get(name), topic_counts.get(name, 0)
        if name not in meta.topics:
            warnings.append(
                f"topic {name} ({found} messages) is in the files but not in {METADATA_FILE}"
            )
        elif listed != found:
            warnings.append(
                f"{METADATA_FILE} says topic {name} has {listed} messages, the files' "
                f"summaries {found}: showing the summaries'"
            )
    return {"files": file_counts, "topics": topic_counts}, warnings


def _from_file(path: Path) -> BagInfo:
    mcap = read_indexed(path)
    summary = mcap.summary
    stats = summary.statistics
    assert stats is not None  # read_indexed refuses a file without statistics
    embedded: dict[str, Any] = {}
    text = mcap.metadata.get("rosbag2", {}).get("serialized_metadata")
    if text:
        document = _yaml(path, text)
        embedded = document.get("rosbag2_bagfile_information", document) if document else {}
    topics: dict[str, TopicSummary] = {}
    for cid, channel in sorted(summary.channels.items()):
        schema = summary.schemas.get(channel.schema_id)
        where = f"{path}: channel {channel.topic}"
        try:
            qos = parse_offered_qos(channel.metadata.get("offered_qos_profiles"), where)
        except QosError as error:
            raise BagError(str(error)) from None
        count = stats.channel_message_counts.get(cid, 0)
        if channel.topic in topics:
            topics[channel.topic].count += count
            topics[channel.topic].offered_qos.extend(qos)
            continue
        first, last = mcap.spans.get(channel.topic, (None, None))
        topics[channel.topic] = TopicSummary(
            name=channel.topic,
            type=schema.name if schema else "(no schema)",
            serialization=channel.message_encoding,
            count=count,
            offered_qos=qos,
            first_ns=first,
            last_ns=last,
        )
    return BagInfo(
        path=path,
        storage="mcap",
        version=embedded.get("version"),
        ros_distro=embedded.get("ros_distro"),
        start_ns=stats.message_start_time,
        end_ns=stats.message_end_time,
        message_count=stats.message_count,
        compression=_compression([mcap]),
        files=[FileSummary(path, path.stat().st_size, stats.message_count)],
        topics=list(topics.values()),
        custom_data={str(k): str(v) for k, v in (embedded.get("custom_data") or {}).items()},
    )


def read_info(bag: str | Path) -> BagInfo:
    """Read what ``bag`` (a rosbag2 directory or a lone ``.mcap`` file) holds.

    Raises ``BagError`` naming the file and the problem: missing, empty,
    truncated, not MCAP, not a ROS 2 bag, no summary, or unreadable metadata.
    """
    path = Path(bag)
    if not path.exists():
        raise BagError(f"{path}: no such bag (neither a directory nor a file)")
    if path.is_dir():
        return _from_directory(path)
    if path.name == METADATA_FILE:
        return _from_directory(path.parent)
    return _from_file(path)


def check_bag(bag: str | Path) -> str:
    """Read every message of ``bag`` and check every chunk's CRC (``bag info --check``).

    Returns one line saying what was read; raises ``BagError`` naming each file that is
    truncated or holds a chunk that fails its CRC or does not decompress.
    """
    problems, chunks, messages = [], 0, 0
    paths = bag_files(bag)
    for path in paths:
        scan = McapScan(path)
        messages += sum(1 for _ in scan.messages())
        chunks += scan.chunks
        if scan.not_mcap or not scan.complete:
            problems.append(f"{path.name}: {scan.problem}")
        damage = [chunk.describe() for chunk in scan.damaged]
        if damage:
            shown = "; ".join(damage[:3]) + (
                f" and {len(damage) - 3} more" if len(damage) > 3 else ""
            )
            problems.append(f"{path.name}: {len(damage)} damaged chunk(s): {shown}")
    if problems:
        raise BagError(
            f"{bag}: check failed: {' | '.join(problems)} (bag_recover keeps every readable chunk)"
        )
    return (
        f"{'Check:':<19}{len(paths)} files, {chunks} chunks, {messages} messages read: "
        "every chunk passes its CRC\n"
    )


# ---------------------------------------------------------------------------------
# Formatting


def _size(nbytes: int) -> str:
    value = float(nbytes)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    return f"{nbytes} B"


#: Longest custom_data value printed whole.
_CUSTOM_WIDTH = 60


def _shorten(text: str) -> str:
    if len(text) <= _CUSTOM_WIDTH:
        return text
    return f"{text[:_CUSTOM_WIDTH]}... ({len(text)} characters)"


def _stamp(ns: int) -> str:
    seconds, rest = divmod(ns, _NS_PER_S)
    local = time.strftime("%b %d %Y %H:%M:%S", time.localtime(seconds))
    return f"{local}.{rest:09d} ({seconds}.{rest:09d})"


def _rows(label: str, rows: list[str]) -> list[str]:
    pad = " " * 19
    if not rows:
        return [f"{label:<19}"]
    return [f"{label:<19}{rows[0]}", *(pad + row for row in rows[1:])]


def format_info(info: BagInfo) -> str:
    """The text ``softarm bag info`` prints (``ros2 bag info``'s layout, plus rate and losses)."""
    lost = info.lost
    duration = info.duration_ns
    lines = _rows("Files:", [f.path.name for f in info.files])
    lines += [
        f"{'Bag size:':<19}{_size(info.size)}",
        f"{'Storage id:':<19}{info.storage}"
        + (f" (rosbag2 metadata version {info.version})" if info.version is not None else ""),
        f"{'ROS Distro:':<19}{info.ros_distro or 'unknown'}",
        f"{'Duration:':<19}{duration // _NS_PER_S}.{duration % _NS_PER_S:09d}s",
        f"{'Start:':<19}{_stamp(info.start_ns)}",
        f"{'End:':<19}{_stamp(info.end_ns)}",
        f"{'Messages:':<19}{info.message_count}",
        f"{'Compression:':<19}{info.compression}",
    ]
    rows = []
    for topic in info.topics:
        rate = topic.rate_hz(duration)
        qos = "; ".join(sorted({q.describe() for q in topic.offered_qos})) or "not recorded"
        row = (
            f"Topic: {topic.name} | Type: {topic.type} | Count: {topic.count} | "
            f"Rate: {f'{rate:.3f} Hz' if rate is not None else 'n/a'} | "
            f"Serialization Format: {topic.serialization} | QoS: {qos}"
        )
        if lost is not None:
            row += f" | Lost: {lost.get(topic.name, 0)}"
        rows.append(row)
    lines += _rows("Topic information:", rows)
    if lost is None:
        lines.append(f"{'Lost messages:':<19}not recorded (not a softarm recorder bag)")
    else:
        detail = ", ".join(f"{t}: {n}" for t, n in sorted(lost.items()) if n)
        lines.append(
            f"{'Lost messages:':<19}{sum(lost.values())}" + (f" ({detail})" if detail else "")
        )
    others = [
        f"{k}: {_shorten(v)}"
        for k, v in sorted(info.custom_data.items())
        if k != LOST_MESSAGES_KEY
    ]
    if others:
        lines += _rows("Custom data:", others)
    if info.warnings:
        lines += _rows("Warnings:", info.warnings)
    return "\n".join(lines) + "\n"
