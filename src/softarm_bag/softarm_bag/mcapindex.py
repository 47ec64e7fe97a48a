"""Reading a finished MCAP file by its summary and indexes, without its message data.

``McapScan`` (``mcapscan``) is the streaming reader that survives truncation;
this is the other way in, for a file that is whole: ``read_indexed`` checks the
file (the one check of its start, ``start_problem``, then the closing magic and the
``ros2`` profile), reads the summary and each topic's first and last log time from
the message indexes (a file without them is scanned once instead).
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.summary import Summary

from softarm_bag.mcapscan import MAGIC, SQLITE_MAGIC, BagError, McapScan, start_problem


@dataclass
class IndexedFile:
    """One whole ``.mcap`` file of a ROS 2 bag: summary, per-topic spans, metadata records."""

    path: Path
    profile: str
    summary: Summary
    spans: dict[str, tuple[int, int]]  #: topic -> (first, last) log time, ns
    metadata: dict[str, dict[str, str]]

    @property
    def compressions(self) -> set[str]:
        """The chunk compressions used ("" for none)."""
        return {chunk.compression for chunk in self.summary.chunk_indexes}


def check_whole(path: Path, stream: BinaryIO) -> None:
    """Raise ``BagError`` unless ``stream`` (of ``path``) is a whole MCAP file."""
    size = path.stat().st_size
    problem = start_problem(stream.read(len(SQLITE_MAGIC)))
    if problem is not None:
        raise BagError(f"{path}: {problem}")
    stream.seek(max(0, size - len(MAGIC)))
    if size < 2 * len(MAGIC) or stream.read(len(MAGIC)) != MAGIC:
        raise BagError(
            f"{path}: truncated: its {size} bytes end without the MCAP footer, so the writer "
            "did not finish it (crash, power loss or kill -9); its completed chunks can be "
            "recovered, but it cannot be read as it is"
        )
    stream.seek(0)


def _index_times(stream: BinaryIO, offset: int) -> list[int]:
    """Log times listed by the MessageIndex record at ``offset``."""
    stream.seek(offset)
    _opcode, length = struct.unpack("<BQ", stream.read(9))
    body = stream.read(length)
    (records_length,) = struct.unpack_from("<I", body, 2)
    count = records_length // 16
    pairs = struct.unpack_from(f"<{2 * count}Q", body, 6)
    return list(pairs[0::2])


def merge_spans(
    spans: dict[str, tuple[int, int]], topic: str, times: Iterable[int]
) -> dict[str, tuple[int, int]]:
    """Widen ``spans[topic]`` (first, last) to cover ``times``; return ``spans``."""
    times = list(times)
    if times:
        low, high = min(times), max(times)
        if topic in spans:
            low, high = min(low, spans[topic][0]), max(high, spans[topic][1])
        spans[topic] = (low, high)
    return spans


def _spans(path: Path, stream: BinaryIO, summary: Summary) -> dict[str, tuple[int, int]]:
    """First and last log time of each topic, from message indexes (or a scan without them)."""
    spans: dict[str, tuple[int, int]] = {}
    indexed = bool(summary.chunk_indexes) and all(
        chunk.message_index_offsets for chunk in summary.chunk_indexes
    )
    if indexed:
        for chunk in summary.chunk_indexes:
            for cid, offset in chunk.message_index_offsets.items():
                merge_spans(spans, summary.channels[cid].topic, _index_times(stream, offset))
    else:
        scan = McapScan(path)
        # The summary repeats the channels: a damaged chunk that held their records
        # leaves their messages nameable.
        named = {cid: channel.topic for cid, channel in summary.channels.items()}
        for channel_id, _seq, log_time, _publish, _data in scan.messages():
            topic = named.get(channel_id)
            if topic is None and channel_id in scan.channels:
                topic = named[channel_id] = scan.channels[channel_id].topic
            if topic is None:
                raise BagError(
                    f"{path}: a message on channel {channel_id}, which has no record (it was "
                    "likely in a damaged chunk): run bag_recover on the bag"
                )
            merge_spans(spans, topic, [log_time])
    return spans


def read_indexed(path: Path) -> IndexedFile:
    """Check and read one whole ``.mcap`` file of a ROS 2 bag (``BagError`` naming it)."""
    if not path.is_file():
        raise BagError(f"{path}: no such file (listed by the bag but missing)")
    with path.open("rb") as stream:
        check_whole(path, stream)
        try:
            reader = SeekingReader(stream, validate_crcs=False)
            header = reader.get_header()
            if header.profile != "ros2":
                raise BagError(
                    f"{path}: an MCAP file with profile {header.profile!r}, not a ROS 2 bag "
                    "(rosbag2 writes profile 'ros2')"
                )
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise BagError(
                    f"{path}: has no summary section (statistics and indexes), which "
                    "rosbag2 writes and its reader needs"
                )
            spans = _spans(path, stream, summary)
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except (McapError, struct.error, KeyError, EOFError) as error:
            raise BagError(f"{path}: damaged MCAP file: {type(error).__name__}: {error}") from None
    return IndexedFile(path, header.profile, summary, spans, metadata)
