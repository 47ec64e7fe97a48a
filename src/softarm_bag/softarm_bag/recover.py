"""Turning a bag that a crash left behind into a complete one.

A kill -9 or a power loss leaves the last ``.mcap`` file without its summary and
footer (and ``metadata.yaml`` describing the bag as it was at the last split).
``recover`` rewrites every such file from its whole chunks (schemas, channels and
messages, bytes and times unchanged) into a complete file with indexes and a
summary, and rebuilds ``metadata.yaml`` from what the files hold, keeping the
``custom_data`` and QoS that were recorded. Complete files are left alone.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.writer import CompressionType, Writer

from softarm_bag.mcapscan import BagError, McapScan
from softarm_bag.metadata import (
    METADATA_FILE,
    BagMetadata,
    FileInfo,
    TopicInfo,
    write_error,
)
from softarm_bag.reader import bag_files
from softarm_bag.writer import LIBRARY
from softarm_common.cli import command_main, report_error


@dataclass
class RecoveryReport:
    """What ``recover`` did: files rewritten and messages kept."""

    bag: Path
    rewritten: dict[str, str] = field(default_factory=dict)
    messages: int = 0
    files: int = 0

    def __str__(self) -> str:
        lines = [f"{self.bag}: {self.files} files, {self.messages} messages"]
        lines += [f"  rewrote {name}: it was {why}" for name, why in self.rewritten.items()]
        if not self.rewritten:
            lines.append("  every file was complete; metadata.yaml rebuilt")
        return "\n".join(lines)


def recover(path: str | Path) -> RecoveryReport:
    """Make the bag at ``path`` complete; return what was done.

    Raises ``BagError`` naming the file when a file holds no MCAP data at all.
    """
    bag = Path(path)
    if not bag.is_dir():
        raise BagError(f"bag {bag} is not a bag directory")
    previous = _previous_metadata(bag)
    metadata = BagMetadata(custom_data=dict(previous.custom_data))
    report = RecoveryReport(bag)
    for file in bag_files(bag):
        scan = McapScan(file)
        messages = list(scan.messages())
        if scan.not_mcap:
            if file.stat().st_size <= 8 + 9:
                file.unlink()  # opened, killed before its header was out: nothing to keep
                continue
            raise BagError(f"{file}: {scan.problem}: cannot recover it")
        if not scan.complete:
            _rewrite(file, scan, messages)
            report.rewritten[file.name] = scan.problem
        info = FileInfo(file.name)
        for channel_id, _seq, log_time, _pub, _data in messages:
            info.add(log_time)
            topic = scan.channels[channel_id].topic
            metadata.counts[topic] = metadata.counts.get(topic, 0) + 1
        metadata.files.append(info)
        for channel in scan.channels.values():
            if channel.topic in metadata.topics:
                continue
            known = previous.topics.get(channel.topic)
            qos = yaml.safe_load(channel.metadata.get("offered_qos_profiles", "")) or []
            metadata.topics[channel.topic] = TopicInfo(
                name=channel.topic,
                msgtype=scan.schemas[channel.schema_id].name,
                offered_qos=qos if qos else (known.offered_qos if known else []),
                type_hash=channel.metadata.get("topic_type_hash", "")
                or (known.type_hash if known else ""),
            )
            metadata.counts.setdefault(channel.topic, 0)
        report.messages += info.message_count
    report.files = len(metadata.files)
    metadata.write(bag)
    return report


def _previous_metadata(bag: Path) -> BagMetadata:
    if not (bag / METADATA_FILE).exists():
        return BagMetadata()
    try:
        return BagMetadata.read(bag)
    except BagError:
        return BagMetadata()


def _rewrite(file: Path, scan: McapScan, messages: list[tuple[int, int, int, int, bytes]]) -> None:
    """Write ``messages`` with the scan's schemas and channels into a complete ``file``."""
    tmp = file.with_name(file.name + ".recovering")
    try:
        with tmp.open("wb") as stream:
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
            for channel_id, sequence, log_time, publish_time, data in messages:
                writer.add_message(channel_ids[channel_id], log_time, data, publish_time, sequence)
            for name, values in scan.metadata.items():
                writer.add_metadata(name, values)
            writer.finish()
        tmp.replace(file)
    except OSError as error:
        raise write_error(file, error) from error


@command_main("bag_recover")
def main(argv: list[str] | None = None) -> int:
    """Console script ``bag_recover BAG...``: make crashed bags complete."""
    parser = argparse.ArgumentParser(
        prog="bag_recover", description="Rebuild bags that a crash left incomplete."
    )
    parser.add_argument("bags", nargs="+", type=Path, help="bag directories")
    args = parser.parse_args(argv)
    code = 0
    for bag in args.bags:
        try:
            print(recover(bag))
        except BagError as error:
            code = report_error("bag_recover", error)  # and go on with the next bag
    return code
