"""Turning a bag that a crash or a damaged disk left behind into a complete one.

A kill -9 or a power loss leaves the last ``.mcap`` file without its summary and
footer; a flipped bit on disk leaves a chunk that fails its CRC. ``recover``
rewrites every such file from its readable chunks (schemas, channels and messages,
bytes and times unchanged) into a complete file with indexes and a summary: a
damaged chunk is skipped and counted, every chunk after it kept (past a corrupted
record header too, when the file's summary says where the next chunk starts; without
one, the report says the rest of the file was unreadable). Messages whose channel
record was in a damaged chunk cannot be named: they are left out and counted. What
is lost is counted against the file's summary whenever it has one. ``metadata.yaml``
is rebuilt from what the files hold, keeping the ``custom_data`` and QoS that were
recorded (from ``metadata.yaml``, or else from the files' own metadata records).

Recovery never loses what was readable:

- by default every file it replaces stays beside its replacement as
  ``<name>.orig`` (``.orig.1``... if taken), ``metadata.yaml`` too; ``output`` writes
  a recovered copy of the bag elsewhere and changes nothing in it; only
  ``backup=False`` replaces files without keeping them;
- it reads and writes only the files in the bag directory: a ``metadata.yaml`` that
  lists a path outside it, or a stray ``.mcap`` it does not list, is refused;
- a file that holds no MCAP data is refused, never deleted (only an empty file, which
  holds nothing, is set aside); the whole bag is checked before anything is written,
  so a refusal changes nothing.
"""

from __future__ import annotations

import argparse
import shutil
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.writer import CompressionType, Writer

from softarm_bag.mcapscan import MAGIC, BagError, DamagedChunk, McapScan
from softarm_bag.metadata import (
    METADATA_FILE,
    BagMetadata,
    FileInfo,
    TopicInfo,
    write_error,
)
from softarm_bag.writer import CUSTOM_DATA_RECORD, LIBRARY
from softarm_common.cli import command_main, report_error

#: Suffix of the originals kept beside what replaced them.
BACKUP_SUFFIX = ".orig"


@dataclass
class RecoveryReport:
    """What ``recover`` did: files rewritten, chunks skipped, messages kept and lost."""

    bag: Path
    #: Where the recovered bag is (the bag itself, or the ``output`` copy).
    output: Path | None = None
    rewritten: dict[str, str] = field(default_factory=dict)
    damaged: dict[str, list[DamagedChunk]] = field(default_factory=dict)
    #: Messages known lost: in damaged chunks, on unnamed channels, or missing against
    #: a file's summary.
    lost_messages: int = 0
    #: Damaged chunks whose message count is unknown.
    lost_unknown: int = 0
    #: Files whose unreadable rest held an unknown number of messages (no summary says).
    lost_unread: int = 0
    #: Files whose rest could not be read: name -> (first byte unread, file size).
    unreadable: dict[str, tuple[int, int]] = field(default_factory=dict)
    #: Messages left out per file: their channel record was in a damaged chunk.
    unnamed: dict[str, int] = field(default_factory=dict)
    #: Files holding nothing, left out of the bag: name -> what became of them.
    set_aside: dict[str, str] = field(default_factory=dict)
    #: Originals kept beside their replacements.
    backups: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    messages: int = 0
    files: int = 0
    #: Nothing needed doing: every file complete, metadata.yaml agrees with them.
    unchanged: bool = False

    def __str__(self) -> str:
        where = self.output if self.output not in (None, self.bag) else self.bag
        head = f"{self.bag}: {self.files} files, {self.messages} messages"
        if where != self.bag:
            head += f" -> recovered copy {where}"
        lines = [head]
        lines += [f"  rewrote {name}: it was {why}" for name, why in self.rewritten.items()]
        for name, chunks in self.damaged.items():
            lines += [f"  skipped in {name}: {chunk.describe()}" for chunk in chunks]
        lines += [
            f"  unreadable in {name}: the rest of the file, bytes {start} to {size} "
            f"({size - start} bytes), could not be read"
            for name, (start, size) in self.unreadable.items()
        ]
        lines += [
            f"  left out of {name}: {count} messages on channels whose records were in a "
            "damaged chunk (they cannot be named)"
            for name, count in self.unnamed.items()
        ]
        lost = [f"{self.lost_messages} messages"] if self.lost_messages else []
        if self.lost_unknown:
            lost.append(f"{self.lost_unknown} chunk(s) of unknown content")
        if self.lost_unread:
            lost.append(f"whatever the unreadable rest of {self.lost_unread} file(s) held")
        if lost:
            lines.append("  lost: " + " and ".join(lost))
        lines += [f"  {name}: {what}" for name, what in self.set_aside.items()]
        lines += [f"  kept the original {path.name} beside it" for path in self.backups]
        lines += [f"  {note}" for note in self.notes]
        if self.unchanged:
            lines.append("  nothing to recover: every file is complete and metadata.yaml agrees")
        elif not self.rewritten and not self.set_aside:
            lines.append("  every file was complete; metadata.yaml rebuilt")
        return "\n".join(lines)


@dataclass
class _File:
    """One file of the bag, scanned: what to do with it."""

    path: Path
    scan: McapScan
    #: The readable messages' count and log-time span (the messages are read again to write).
    info: FileInfo
    #: Readable messages per channel id.
    counts: dict[int, int]
    #: keep (complete, undamaged), rewrite, or empty (nothing in it to read).
    action: str
    #: Why it is rewritten.
    why: str = ""
    #: Readable messages on channels without a channel record: left out.
    unnamed: int = 0
    #: Messages its summary counts (None: it has no readable summary).
    summary: int | None = None


def recover(
    path: str | Path, *, output: str | Path | None = None, backup: bool = True
) -> RecoveryReport:
    """Make the bag at ``path`` complete; return what was done.

    ``output``: write the recovered bag there (a new directory) and leave ``path``
    as it is. ``backup`` (in place): keep each replaced original as ``<name>.orig``.
    Raises ``BagError`` naming the file and the problem when the bag cannot be
    recovered; then nothing was changed.
    """
    bag = Path(path)
    if not bag.is_dir():
        raise BagError(f"bag {bag} is not a bag directory")
    out = _check_output(bag, Path(output)) if output is not None else None
    report = RecoveryReport(bag, out or bag)
    previous, paths = _bag_files(bag, report)
    files = [_scan(file) for file in paths]
    readable = [f for f in files if f.action != "empty"]
    if not readable:
        raise BagError(
            f"bag {bag}: no file holds any MCAP data ({', '.join(p.name for p in paths)}): "
            "nothing to recover; nothing changed"
        )
    custom_data, known_topics = _recorded(previous, readable)
    metadata = _rebuild(readable, custom_data, known_topics)
    for file in files:
        _account(file, report)
    report.files = len(metadata.files)
    report.messages = metadata.message_count
    if out is None and previous is not None and _agrees(previous, metadata, files):
        report.unchanged = True
        return report
    if out is not None:
        _write_copy(out, files, metadata)
    else:
        _write_in_place(bag, files, metadata, backup, report)
    return report


def _check_output(bag: Path, out: Path) -> Path:
    """``out`` if it can take a recovered copy of ``bag``: new, and not the bag or in it."""
    source, target = bag.resolve(), out.resolve()
    if target == source or source in target.parents:
        raise BagError(
            f"output {out} is the bag {bag} or inside it: give a new directory elsewhere "
            "(or no output, to recover in place keeping the originals)"
        )
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise BagError(f"output {out} already exists: give a new directory")
    return out


def _bag_files(bag: Path, report: RecoveryReport) -> tuple[BagMetadata | None, list[Path]]:
    """The previous metadata (None if none is readable) and the files to recover."""
    meta_path = bag / METADATA_FILE
    previous: BagMetadata | None = None
    if meta_path.is_file():
        try:
            previous = BagMetadata.read(bag)
        except BagError as error:
            report.notes.append(
                f"{METADATA_FILE} was unreadable ({error}); rebuilt from the files"
            )
    if previous is not None and previous.files:
        missing = [
            f.path
            for f in previous.files
            if Path(f.path).name == f.path and not (bag / f.path).exists()
        ]
        if missing:
            report.notes.append(f"{METADATA_FILE} listed {', '.join(missing)}, missing: left out")
            previous.files = [f for f in previous.files if f.path not in missing]
        if not previous.files:
            raise BagError(f"bag {bag}: every file {METADATA_FILE} lists is missing")
        return previous, previous.file_paths(bag)  # refuses outside paths and strays
    found = sorted(bag.glob("*.mcap"), key=_file_index)
    if not found:
        raise BagError(f"bag {bag} holds no .mcap file: nothing to recover")
    return previous, found


def _file_index(path: Path) -> tuple[int, str]:
    stem = path.stem.rpartition("_")[2]
    return (int(stem) if stem.isdigit() else -1, path.name)


def _scan(path: Path) -> _File:
    """Scan one file; refuse (``BagError``) one that holds something other than MCAP.

    Messages on a channel that has no channel record by the end of the scan (it was
    in a damaged chunk) are counted apart: they cannot be written to a named topic.
    """
    scan = McapScan(path)
    # Per channel id: count, first and last log time.
    spans: dict[int, list[int]] = {}
    for channel_id, _seq, log_time, _pub, _data in scan.messages():
        span = spans.get(channel_id)
        if span is None:
            spans[channel_id] = [1, log_time, log_time]
        else:
            span[0] += 1
            span[1], span[2] = min(span[1], log_time), max(span[2], log_time)
    named = {cid: span for cid, span in spans.items() if cid in scan.channels}
    info = FileInfo(path.name)
    if named:
        info.start_ns = min(span[1] for span in named.values())
        info.end_ns = max(span[2] for span in named.values())
        info.message_count = sum(span[0] for span in named.values())
    counts = {cid: span[0] for cid, span in named.items()}
    unnamed = sum(span[0] for cid, span in spans.items() if cid not in named)
    if scan.not_mcap:
        with path.open("rb") as stream:
            head = stream.read(len(MAGIC))
        if MAGIC.startswith(head):  # empty, or killed before its magic was out
            return _File(path, scan, info, counts, "empty")
        raise BagError(f"{path}: {scan.problem}: cannot recover it; nothing changed")
    summary = _summary_count(path)
    why = ""
    if not scan.complete:
        why = scan.problem
    elif scan.damaged:
        why = f"{len(scan.damaged)} damaged chunk(s)"
    elif unnamed:
        why = f"{unnamed} messages on channels without a channel record"
    elif summary is not None and summary > info.message_count:
        why = f"short of messages: its summary counts {summary}, {info.message_count} readable"
    action = "rewrite" if why else "keep"
    return _File(path, scan, info, counts, action, why, unnamed, summary)


def _recorded(
    previous: BagMetadata | None, files: list[_File]
) -> tuple[dict[str, str], dict[str, TopicInfo]]:
    """``custom_data`` and topics as recorded: metadata.yaml, else the files' records.

    ``custom_data`` is the newest the bag holds. ``metadata.yaml`` is written as each
    file opens, and the recorder's loss counts go on changing after that, into that
    file's own records (``CUSTOM_DATA_RECORD``, written again at each flush that
    changed them): so the last file's records, read in order, are newer.
    """
    if previous is not None:
        custom = dict(previous.custom_data)
        last = files[-1]
        if previous.files and last.path.name == previous.files[-1].path:
            custom.update(_custom_records(last))
        return custom, dict(previous.topics)
    custom = {}
    topics: dict[str, TopicInfo] = {}
    for file in files:
        custom.update(_custom_records(file))
        embedded = _embedded(file)
        if embedded is not None:
            topics.update(embedded.topics)
    return custom, topics


def _custom_records(file: _File) -> dict[str, str]:
    """The newest ``custom_data`` ``file`` holds: its last record, or its rosbag2 one."""
    custom = dict(file.scan.metadata.get(CUSTOM_DATA_RECORD, {}))
    embedded = _embedded(file)
    if embedded is not None:
        custom.update(embedded.custom_data)
    return custom


def _embedded(file: _File) -> BagMetadata | None:
    """The metadata ``file``'s ``rosbag2`` record holds; None without one or if it is bad."""
    text = file.scan.metadata.get("rosbag2", {}).get("serialized_metadata")
    if not text:
        return None
    try:
        return BagMetadata.parse(text, file.path)
    except BagError:
        return None


def _rebuild(
    files: list[_File], custom_data: dict[str, str], known: dict[str, TopicInfo]
) -> BagMetadata:
    """The bag's metadata from what ``files`` hold."""
    metadata = BagMetadata(custom_data=custom_data)
    for file in files:
        scan = file.scan
        for channel_id, count in file.counts.items():  # named channels only (``_scan``)
            topic = scan.channels[channel_id].topic
            metadata.counts[topic] = metadata.counts.get(topic, 0) + count
        metadata.files.append(file.info)
        for channel in scan.channels.values():
            if channel.topic in metadata.topics:
                continue
            recorded = known.get(channel.topic)
            qos = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "")) or []
            schema = scan.schemas.get(channel.schema_id)
            metadata.topics[channel.topic] = TopicInfo(
                name=channel.topic,
                msgtype=schema.name if schema else (recorded.msgtype if recorded else ""),
                offered_qos=qos if qos else (recorded.offered_qos if recorded else []),
                type_hash=channel.metadata.get("topic_type_hash", "")
                or (recorded.type_hash if recorded else ""),
            )
            metadata.counts.setdefault(channel.topic, 0)
    return metadata


def _account(file: _File, report: RecoveryReport) -> None:
    """Add what ``file`` lost to ``report``.

    Against the file's summary when it has one (the shortfall of what was kept is
    exact, whatever was skipped); else what the damaged chunks and unnamed channels
    held, and the unreadable rest of the file, whose content is unknown.
    """
    name, scan = file.path.name, file.scan
    if file.action == "empty":
        return
    if file.action == "rewrite":
        report.rewritten[name] = file.why
    if scan.damaged:
        report.damaged[name] = list(scan.damaged)
    if file.unnamed:
        report.unnamed[name] = file.unnamed
    unread = scan.unread_from is not None and not scan.complete
    if unread:
        report.unreadable[name] = (scan.unread_from or 0, scan.size)
    counts = [chunk.messages for chunk in scan.damaged]
    known = sum(c for c in counts if c is not None) + file.unnamed
    if file.summary is not None:
        report.lost_messages += max(file.summary - file.info.message_count, known)
    else:
        report.lost_messages += known
        report.lost_unknown += sum(c is None for c in counts)
        report.lost_unread += unread


def _summary_count(path: Path) -> int | None:
    """Messages a complete file's summary says it holds (None if it cannot say)."""
    try:
        with path.open("rb") as stream:
            summary = SeekingReader(stream, validate_crcs=False).get_summary()
    except (McapError, OSError, ValueError, KeyError, EOFError, IndexError, struct.error):
        return None
    if summary is None or summary.statistics is None:
        return None
    return int(summary.statistics.message_count)


def _agrees(previous: BagMetadata, rebuilt: BagMetadata, files: list[_File]) -> bool:
    """Whether nothing needs doing: files complete, metadata.yaml saying what they hold."""
    if any(f.action != "keep" for f in files):
        return False
    listed = [(f.path, f.message_count) for f in previous.files]
    found = [(f.path, f.message_count) for f in rebuilt.files]
    return listed == found and previous.counts == rebuilt.counts


def _write_copy(out: Path, files: list[_File], metadata: BagMetadata) -> None:
    """Write the recovered bag into the new directory ``out``."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        for file in files:
            if file.action == "keep":
                shutil.copy2(file.path, out / file.path.name)
            elif file.action == "rewrite":
                _rewrite(file, out / file.path.name, metadata)
    except OSError as error:
        raise write_error(out, error) from error
    metadata.write(out)


def _write_in_place(
    bag: Path, files: list[_File], metadata: BagMetadata, backup: bool, report: RecoveryReport
) -> None:
    """Replace the damaged files (keeping the originals unless ``backup`` is False)."""
    for file in files:
        if file.action == "rewrite":
            tmp = file.path.with_name(file.path.name + ".recovering")
            _rewrite(file, tmp, metadata)
            if backup:
                report.backups.append(_set_aside(file.path))
            _replace(tmp, file.path)
        elif file.action == "empty":
            size = file.path.stat().st_size
            if backup:
                kept = _set_aside(file.path)
                report.backups.append(kept)
                report.set_aside[file.path.name] = f"{size} bytes, no data: moved to {kept.name}"
            else:
                file.path.unlink()
                report.set_aside[file.path.name] = f"{size} bytes, no data: removed"
    meta_path = bag / METADATA_FILE
    if backup and meta_path.exists():
        report.backups.append(_set_aside(meta_path, copy=True))
    metadata.write(bag)


def _set_aside(path: Path, *, copy: bool = False) -> Path:
    """Keep ``path`` under the first free ``<name>.orig[.N]``; return where."""
    target = path.with_name(path.name + BACKUP_SUFFIX)
    index = 0
    while target.exists():
        index += 1
        target = path.with_name(f"{path.name}{BACKUP_SUFFIX}.{index}")
    try:
        if copy:
            shutil.copy2(path, target)
        else:
            path.rename(target)
    except OSError as error:
        raise write_error(target, error) from error
    return target


def _replace(tmp: Path, path: Path) -> None:
    try:
        tmp.replace(path)
    except OSError as error:
        raise write_error(path, error) from error


def _rewrite(file: _File, target: Path, metadata: BagMetadata) -> None:
    """Write ``file``'s messages, schemas and channels into a complete file ``target``."""
    scan = file.scan
    try:
        with target.open("wb") as stream:
            writer = Writer(stream, compression=CompressionType.NONE)
            writer.start(profile=scan.profile or "ros2", library=LIBRARY + " (recovered)")
            schema_ids = {
                sid: writer.register_schema(s.name, s.encoding, s.data)
                for sid, s in scan.schemas.items()
            }
            channel_ids = {
                cid: writer.register_channel(
                    c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), c.metadata
                )
                for cid, c in scan.channels.items()
            }
            messages = McapScan(file.path).messages()  # read again, a chunk at a time
            for channel_id, sequence, log_time, publish_time, data in messages:
                target_id = channel_ids.get(channel_id)
                if target_id is not None:  # else unnamed: left out, counted (``_scan``)
                    writer.add_message(target_id, log_time, data, publish_time, sequence)
            records: dict[str, Any] = dict(scan.metadata)
            records["rosbag2"] = {"serialized_metadata": metadata.to_yaml()}
            for name, values in records.items():
                writer.add_metadata(name, values)
            writer.finish()
    except OSError as error:
        target.unlink(missing_ok=True)
        raise write_error(target, error) from error


@command_main("bag_recover")
def main(argv: list[str] | None = None) -> int:
    """Console script ``bag_recover BAG... [-o OUT] [--no-backup]``: complete crashed bags."""
    parser = argparse.ArgumentParser(
        prog="bag_recover",
        description="Rebuild bags that a crash left incomplete or a damaged disk corrupted. "
        "In place, each replaced original is kept beside it as <name>.orig.",
    )
    parser.add_argument("bags", nargs="+", type=Path, help="bag directories")
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="write the recovered bag into this new directory; the bag is not changed "
        "(one bag only)",
    )
    parser.add_argument(
        "--no-backup",
        dest="backup",
        action="store_false",
        help="in place, replace damaged files without keeping the originals",
    )
    args = parser.parse_args(argv)
    if args.output is not None and len(args.bags) != 1:
        parser.error("--output takes one bag")
    code = 0
    for bag in args.bags:
        try:
            print(recover(bag, output=args.output, backup=args.backup))
        except BagError as error:
            code = report_error("bag_recover", error)  # and go on with the next bag
    return code
