"""A streaming MCAP reader that survives truncation: what a crash leaves behind.

``McapScan`` walks the records of one ``.mcap`` file from the start, without the
summary or the indexes, so it reads a file whose writer was killed: every record
that is whole (a chunk is one record) is read; the first record that runs past the
end of the file ends the scan and is described in ``problem``. A chunk that fails
to decompress or its CRC (a flipped bit on disk) is skipped, not read, and listed
in ``damaged`` with what it held, and the scan goes on with the next record, so one
bad chunk never costs the chunks after it. A record header (opcode and length) has
no CRC: one that is corrupted (a length that runs past the end, a record that does
not parse) in a file that still ends with its footer and summary is skipped too,
the scan going on at the next record the summary indexes (a chunk, a metadata
record, the summary) and listing the bytes it skipped in ``damaged``; without a
usable summary the rest of the file cannot be found and the scan ends there, as
at a crash. A chunk whose corrupted opcode made the scan step over it unread is
found missing when the scan reaches the summary's chunk index, and listed in
``damaged`` too (its messages were not read, but it is never silent). The dataset
builder, the reading API and ``recover`` all read through it.
"""

from __future__ import annotations

import bisect
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import zstandard

from softarm_common.errors import SoftarmError

MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_RECORD = struct.Struct("<BQ")
_MESSAGE = struct.Struct("<HIQQ")
#: A message record from its opcode on: the record header, then the message header.
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")
_CHUNK = struct.Struct("<QQQI")
#: A footer record with its header: opcode, length, summary_start, summary_offset_start, CRC.
_FOOTER = struct.Struct("<BQQQI")
#: A chunk index from its start: message start and end time, chunk_start_offset, chunk_length.
_CHUNK_INDEX = struct.Struct("<QQQQ")
#: The records a scan reads; the others (indexes, the summary's copies) it steps over.
#: The chunk index (in the summary, after every chunk) says whether a chunk was missed.
_READ = frozenset(
    {
        OP_HEADER,
        OP_FOOTER,
        OP_SCHEMA,
        OP_CHANNEL,
        OP_MESSAGE,
        OP_CHUNK,
        OP_CHUNK_INDEX,
        OP_METADATA,
    }
)


class BagError(SoftarmError):
    """A bag cannot be read, written or recovered; the message names the file."""


def start_problem(head: bytes) -> str | None:
    """Why a file that starts with ``head`` (16 bytes or more) is no MCAP file, or None."""
    if not head:
        return "the file is empty (0 bytes), not an MCAP bag file"
    if head.startswith(SQLITE_MAGIC):
        return (
            "a SQLite3 (.db3) rosbag2 file; only MCAP storage is read here "
            "(convert it with 'ros2 bag convert' on a ROS install)"
        )
    if not head.startswith(MAGIC):
        return f"not an MCAP file (it starts with {head[:8]!r}, not the MCAP magic)"
    return None


@dataclass(frozen=True)
class SchemaRecord:
    """An MCAP schema: ``name`` is the type (``pkg/msg/Type``), ``data`` its definition."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class ChannelRecord:
    """An MCAP channel: one topic with its schema and rosbag2 metadata."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


@dataclass(frozen=True)
class DamagedChunk:
    """A chunk the scan skipped (or bytes, at a corrupted header): where, why, what it held."""

    offset: int  #: byte offset of the chunk record (or of the skipped bytes) in the file
    problem: str
    start_ns: int  #: log time of its first message (from the chunk's header or index)
    end_ns: int  #: log time of its last message
    #: Messages it held, when its records can still be counted (None: unknown).
    messages: int | None
    #: Where the skipped bytes end, when a corrupted record header made the scan skip
    #: from ``offset`` to the next record the summary indexes; 0 for one chunk skipped.
    end: int = 0
    #: Chunks the skipped bytes held (by the summary's chunk index).
    chunks: int = 1

    def describe(self) -> str:
        """One phrase: where the chunk is, what is wrong and what it held."""
        held = (
            "an unknown number of messages"
            if self.messages is None
            else (f"{self.messages} messages")
        )
        times = f"log times {self.start_ns} to {self.end_ns} ns"
        if not self.end:
            return f"chunk at byte {self.offset} ({held}, {times}) {self.problem}"
        what = f"{self.chunks} chunk(s) of {held}, {times}" if self.chunks else "no chunk"
        return f"bytes {self.offset} to {self.end} ({what}) {self.problem}"


@dataclass(frozen=True)
class _IndexedChunk:
    """A chunk as the summary's chunk index gives it."""

    start: int  #: byte offset of its record
    size: int  #: bytes of its record, header included
    start_ns: int
    end_ns: int
    message_indexes: tuple[int, ...]  #: offsets of its message index records


@dataclass(frozen=True)
class _Summary:
    """What a scan needs of a file's summary to go on past a corrupted record header."""

    chunks: dict[int, _IndexedChunk]  #: by start offset
    #: Where records start that the summary indexes (chunks, metadata, the summary), sorted.
    starts: list[int]


@dataclass
class McapScan:
    """One pass over an MCAP file; ``messages()`` fills the other fields as it goes."""

    path: Path
    profile: str = ""
    schemas: dict[int, SchemaRecord] = field(default_factory=dict)
    channels: dict[int, ChannelRecord] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False
    problem: str = ""
    #: Where the bytes start that the scan could not read to the end of the file (None:
    #: it read to the end, or to a record boundary where a crash cut the file).
    unread_from: int | None = None
    size: int = 0  #: bytes in the file
    #: The file is no MCAP file at all (``start_problem``), so nothing in it can be read.
    not_mcap: bool = False
    chunks: int = 0
    #: Chunks skipped because they fail their CRC or do not decompress, and bytes or
    #: chunks skipped at a corrupted record header.
    damaged: list[DamagedChunk] = field(default_factory=list)
    #: Only messages of these topics are yielded (None: all); others are not even copied.
    topics: frozenset[str] | None = None
    _skip: set[int] = field(default_factory=set)
    #: The file's summary (None: none usable), read at the first sign of a corrupted
    #: record header (``_indexed``).
    _summary: _Summary | None = None
    _summary_read: bool = False
    #: Where the chunks start that the scan found (read, damaged or skipped).
    _found: set[int] = field(default_factory=set)

    def messages(self) -> Iterator[tuple[int, int, int, int, bytes]]:
        """Yield ``(channel_id, sequence, log_time, publish_time, data)`` in file order.

        The file is read a record at a time (a chunk is one record), so a bag of
        hours holds one chunk in memory, not the whole file.
        """
        try:
            stream = self.path.open("rb")
        except OSError as error:
            raise BagError(f"cannot read {self.path}: {error.strerror}") from error
        with stream:
            problem = start_problem(stream.read(len(SQLITE_MAGIC)))
            if problem is not None:
                self.problem = problem
                self.not_mcap = True
                return
            stream.seek(len(MAGIC))
            self.size = os.fstat(stream.fileno()).st_size
            yield from self._walk(stream, self.size)

    def _walk(self, stream: BinaryIO, end: int) -> Iterator[tuple[int, int, int, int, bytes]]:
        # last: where the last record read whole starts; resumed: where the walk last
        # went on past a corrupted header (each resumption goes further, so it ends).
        pos = last = resumed = len(MAGIC)
        while pos + 9 <= end:
            header = stream.read(9)
            if len(header) < 9:
                break
            opcode, length = _RECORD.unpack(header)
            body = pos + 9
            if body + length > end:
                bad = f"a record 0x{opcode:02x} of {length} bytes, past the {end}-byte file's end"
                problem = (
                    f"truncated at byte {pos}: record 0x{opcode:02x} of {length} bytes "
                    f"runs past the end ({end} bytes)"
                )
            elif opcode not in _READ:
                stream.seek(length, os.SEEK_CUR)
                pos, last = body + length, pos
                continue
            else:
                record = memoryview(stream.read(length))
                if len(record) < length:
                    self.problem = f"truncated at byte {pos}: the file shrank while it was read"
                    self.unread_from = pos
                    return
                messages: list[tuple[int, int, int, int, bytes]] = []
                try:
                    if opcode == OP_CHUNK:
                        self._found.add(pos)
                        inner = self._chunk(record, pos)
                        if inner is not None:
                            messages = self._chunk_records(inner)
                            self.chunks += 1
                    elif opcode == OP_MESSAGE:
                        if _U16.unpack_from(record, 0)[0] not in self._skip:
                            messages = [_message(record)]
                    elif opcode == OP_CHUNK_INDEX:
                        self._check_found(record, stream, end)
                        stream.seek(body + length)
                    elif opcode == OP_FOOTER:
                        if stream.read(len(MAGIC)) == MAGIC:
                            self.complete = True
                            return
                        raise ValueError("not followed by the closing magic")
                    else:
                        self._record(opcode, record)
                except (struct.error, UnicodeDecodeError, IndexError, ValueError) as error:
                    bad = f"a record 0x{opcode:02x} of {length} bytes that does not parse: {error}"
                    problem = f"a malformed record near byte {pos}: {error}"
                    if opcode == OP_FOOTER:
                        problem = "the footer is not followed by the closing magic"
                else:
                    pos, last = body + length, pos
                    yield from messages
                    continue
            resume = self._skip_bad_header(stream, end, pos, max(last, resumed), bad)
            if resume is None:
                self.problem, self.unread_from = problem, pos
                return
            stream.seek(resume)
            pos = resumed = resume
        self.problem = f"truncated at byte {pos}: no footer (the writer did not finish)"
        if pos < end:
            self.unread_from = pos

    def _indexed(self, stream: BinaryIO, end: int) -> _Summary | None:
        """The file's summary, read once (None: it has none usable); moves ``stream``."""
        if not self._summary_read:
            self._summary, self._summary_read = _read_summary(stream, end), True
        return self._summary

    def _skip_bad_header(
        self, stream: BinaryIO, end: int, pos: int, floor: int, bad: str
    ) -> int | None:
        """Where to go on past the corrupted record at ``pos``, listing what is skipped.

        The next record after ``floor`` (the last record read whole, or the last place
        the walk went on from) that the summary indexes, other than ``pos`` itself; None
        (the scan ends there) when the file has no usable summary or nothing follows.
        """
        summary = self._indexed(stream, end)
        if summary is None:
            return None
        after = bisect.bisect_right(summary.starts, floor)
        following = [s for s in summary.starts[after : after + 2] if s != pos]
        if not following:
            return None
        resume = following[0]
        if resume < pos:
            # The record before ``pos`` claims bytes past the next indexed record: its
            # length is what is corrupted. That record was read; go back and read on.
            self.damaged.append(
                DamagedChunk(
                    floor,
                    f"hold a record whose header is corrupted (its length runs to byte {pos}, "
                    f"past the record the file's summary indexes at byte {resume}): "
                    "read on from there",
                    0,
                    0,
                    0,
                    end=resume,
                    chunks=0,
                )
            )
            return resume
        chunk = summary.chunks.get(pos)
        self._found.add(pos)
        problem = (
            f"start with a corrupted record header ({bad}): skipped to the next record "
            "the file's summary indexes"
        )
        if chunk is None:
            self.damaged.append(DamagedChunk(pos, problem, 0, 0, 0, end=resume, chunks=0))
        else:
            held = _indexed_messages(stream, chunk, pos, resume)
            self.damaged.append(
                DamagedChunk(pos, problem, chunk.start_ns, chunk.end_ns, held, end=resume)
            )
        return resume

    def _check_found(self, record: memoryview, stream: BinaryIO, end: int) -> None:
        """List the chunk a chunk index ``record`` gives in ``damaged`` if it was missed.

        A chunk whose opcode is corrupted is stepped over as an unknown record, and one
        that a corrupted length before it jumps over is not read as a chunk: the chunk
        index, after every chunk, is where the scan can tell. Only a summary that checks
        out (``_read_summary``) is believed, so a damaged summary raises no false alarm.
        """
        try:
            start = _CHUNK_INDEX.unpack_from(record, 0)[2]
        except struct.error:
            return
        if start in self._found:
            return
        summary = self._indexed(stream, end)
        chunk = summary.chunks.get(start) if summary is not None else None
        if chunk is None:
            return
        self._found.add(start)
        self.damaged.append(
            DamagedChunk(
                chunk.start,
                "was stepped over, not read: a record header before or at it is corrupted "
                "(the file's summary indexes a chunk there)",
                chunk.start_ns,
                chunk.end_ns,
                _indexed_messages(stream, chunk, chunk.start, end),
            )
        )

    def _chunk(self, record: memoryview, offset: int) -> memoryview | None:
        """The chunk's records, or None (the chunk listed in ``damaged``) if unreadable."""
        start, end, size, crc = _CHUNK.unpack_from(record, 0)
        inner: memoryview | None = None
        try:
            compression, at = _string(record, _CHUNK.size)
            (length,) = _U64.unpack_from(record, at)
            payload = record[at + 8 : at + 8 + length]
        except (struct.error, IndexError, UnicodeDecodeError):
            self.damaged.append(DamagedChunk(offset, "has a malformed header", start, end, None))
            return None
        try:
            if compression == "zstd":
                inner = memoryview(zstandard.ZstdDecompressor().decompress(payload, size))
            elif compression == "":
                inner = payload
            else:
                problem = f"has unsupported compression {compression!r}"
        except zstandard.ZstdError as error:
            problem = f"does not decompress ({error})"
        if inner is not None:
            if not crc or zlib.crc32(inner) == crc:
                return inner
            problem = "fails its CRC"
        count = _count_messages(inner) if inner is not None else None
        self.damaged.append(DamagedChunk(offset, problem, start, end, count))
        return None

    def _chunk_records(self, data: memoryview | bytes) -> list[tuple[int, int, int, int, bytes]]:
        """The messages of a chunk's records, reading its other records on the way.

        The hot loop of reading and playing bags: a message record's header and its
        message header are one unpack, and the chunk's messages come back as one list
        (a generator's resumption per message cost a third of the read).
        """
        # One copy of the chunk: a slice of bytes is one object, of a memoryview two.
        data = bytes(data)
        pos, end, skip = 0, len(data), self._skip
        messages: list[tuple[int, int, int, int, bytes]] = []
        append = messages.append
        record_header, message_header = _RECORD.unpack_from, _MESSAGE_RECORD.unpack_from
        while pos < end:
            opcode, length = record_header(data, pos)
            stop = pos + 9 + length
            if stop > end:
                raise IndexError(f"a record of {length} bytes runs past its chunk")
            if opcode == OP_MESSAGE:
                if length < _MESSAGE.size:
                    raise IndexError(f"a message record of {length} bytes has no header")
                _, _, channel, sequence, log_time, publish_time = message_header(data, pos)
                if channel not in skip:
                    payload = data[pos + _MESSAGE_RECORD.size : stop]
                    append((channel, sequence, log_time, publish_time, payload))
            else:
                self._record(opcode, memoryview(data)[pos + 9 : stop])
            pos = stop
        return messages

    def _record(self, opcode: int, body: memoryview) -> None:
        """Read a schema, channel, metadata or header record (others are skipped)."""
        if opcode == OP_SCHEMA:
            (sid,) = _U16.unpack_from(body, 0)
            name, at = _string(body, 2)
            encoding, at = _string(body, at)
            (length,) = _U32.unpack_from(body, at)
            self.schemas[sid] = SchemaRecord(
                sid, name, encoding, bytes(body[at + 4 : at + 4 + length])
            )
        elif opcode == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, at = _string(body, 4)
            encoding, at = _string(body, at)
            meta, _ = _string_map(body, at)
            self.channels[cid] = ChannelRecord(cid, sid, topic, encoding, meta)
            if self.topics is not None and topic not in self.topics:
                self._skip.add(cid)
        elif opcode == OP_METADATA:
            name, at = _string(body, 0)
            self.metadata[name] = _string_map(body, at)[0]
        elif opcode == OP_HEADER:
            self.profile = _string(body, 0)[0]


def _read_summary(stream: BinaryIO, end: int) -> _Summary | None:
    """The chunk index and record starts of the file's summary; None if it has none usable.

    Usable: the file ends with the closing magic after a footer whose summary passes
    the footer's CRC (when it has one) and whose records all parse.
    """
    footer_at = end - len(MAGIC) - _FOOTER.size
    if footer_at < len(MAGIC):
        return None
    stream.seek(footer_at)
    tail = stream.read(_FOOTER.size + len(MAGIC))
    if len(tail) < _FOOTER.size + len(MAGIC) or tail[_FOOTER.size :] != MAGIC:
        return None
    opcode, length, summary_start, _offsets, crc = _FOOTER.unpack_from(tail)
    if opcode != OP_FOOTER or length != _FOOTER.size - 9:
        return None
    if not len(MAGIC) < summary_start <= footer_at:
        return None
    stream.seek(summary_start)
    data = memoryview(stream.read(footer_at - summary_start))
    if len(data) < footer_at - summary_start:
        return None
    if crc and zlib.crc32(tail[: _FOOTER.size - 4], zlib.crc32(data)) != crc:
        return None
    chunks: dict[int, _IndexedChunk] = {}
    starts = {summary_start}
    pos = 0
    try:
        while pos < len(data):
            opcode, length = _RECORD.unpack_from(data, pos)
            body, pos = pos + 9, pos + 9 + length
            if pos > len(data):
                return None
            if opcode == OP_CHUNK_INDEX:
                chunk = _chunk_index(data, body)
                if not len(MAGIC) <= chunk.start < chunk.start + chunk.size <= summary_start:
                    return None
                chunks[chunk.start] = chunk
                starts.add(chunk.start)
            elif opcode == OP_METADATA_INDEX:
                (offset,) = _U64.unpack_from(data, body)
                if not len(MAGIC) <= offset < summary_start:
                    return None
                starts.add(offset)
    except struct.error:
        return None
    return _Summary(chunks, sorted(starts))


def _chunk_index(data: memoryview, at: int) -> _IndexedChunk:
    """The chunk index record whose body starts at ``at`` (``struct.error`` if cut short)."""
    start_ns, end_ns, start, size = _CHUNK_INDEX.unpack_from(data, at)
    (map_length,) = _U32.unpack_from(data, at + _CHUNK_INDEX.size)
    first = at + _CHUNK_INDEX.size + 4
    if first + map_length > len(data):
        raise struct.error("a chunk index's message index offsets run past its record")
    offsets = tuple(
        _U64.unpack_from(data, entry + 2)[0] for entry in range(first, first + map_length, 10)
    )
    return _IndexedChunk(start, size, start_ns, end_ns, offsets)


def _indexed_messages(stream: BinaryIO, chunk: _IndexedChunk, start: int, stop: int) -> int | None:
    """Messages ``chunk`` held by its message index records; None when they cannot say.

    The records must lie in the skipped bytes (``start`` to ``stop``) and be whole.
    """
    if not chunk.message_indexes:
        return None
    count = 0
    for offset in chunk.message_indexes:
        if not start < offset < stop - 15:
            return None
        stream.seek(offset)
        head = stream.read(15)
        if len(head) < 15:
            return None
        opcode, length, _channel, records = struct.unpack("<BQHI", head)
        if opcode != OP_MESSAGE_INDEX or length != 6 + records or records % 16:
            return None
        if offset + 9 + length > stop:
            return None
        count += records // 16
    return count


def _count_messages(data: memoryview) -> int | None:
    """Message records in a damaged chunk's records, or None when they do not parse."""
    pos, end, count = 0, len(data), 0
    try:
        while pos < end:
            opcode, length = _RECORD.unpack_from(data, pos)
            pos += 9 + length
            count += opcode == OP_MESSAGE
    except struct.error:
        return None
    return count if pos == end else None


def _message(body: memoryview) -> tuple[int, int, int, int, bytes]:
    channel, sequence, log_time, publish_time = _MESSAGE.unpack_from(body, 0)
    return channel, sequence, log_time, publish_time, bytes(body[_MESSAGE.size :])


def _string(data: memoryview, at: int) -> tuple[str, int]:
    (length,) = _U32.unpack_from(data, at)
    start = at + 4
    if start + length > len(data):
        raise IndexError("string runs past its record")
    return str(data[start : start + length], "utf-8"), start + length


def _string_map(data: memoryview, at: int) -> tuple[dict[str, str], int]:
    (length,) = _U32.unpack_from(data, at)
    pos, end = at + 4, at + 4 + length
    result: dict[str, str] = {}
    while pos < end:
        key, pos = _string(data, pos)
        value, pos = _string(data, pos)
        result[key] = value
    return result, end
