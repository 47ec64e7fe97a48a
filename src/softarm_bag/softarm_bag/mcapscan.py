"""A streaming MCAP reader that survives truncation: what a crash leaves behind.

``McapScan`` walks the records of one ``.mcap`` file from the start, without the
summary or the indexes, so it reads a file whose writer was killed: every record
that is whole (a chunk is one record) is read; the first record that runs past the
end of the file ends the scan and is described in ``problem``. A chunk that fails
to decompress or its CRC (a flipped bit on disk) is skipped, not read, and listed
in ``damaged`` with what it held, and the scan goes on with the next record, so one
bad chunk never costs the chunks after it. The dataset builder, the reading API and
``recover`` all read through it.
"""

from __future__ import annotations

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
OP_METADATA = 0x0C

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_RECORD = struct.Struct("<BQ")
_MESSAGE = struct.Struct("<HIQQ")
#: A message record from its opcode on: the record header, then the message header.
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")
_CHUNK = struct.Struct("<QQQI")
#: The records a scan reads; the others (indexes, the summary's copies) it steps over.
_READ = frozenset({OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_METADATA})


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
    """A chunk the scan skipped: where it is, why, and what it held."""

    offset: int  #: byte offset of the chunk record in the file
    problem: str
    start_ns: int  #: log time of its first message (from the chunk's header)
    end_ns: int  #: log time of its last message
    #: Messages it held, when its records can still be counted (None: unknown).
    messages: int | None

    def describe(self) -> str:
        """One phrase: where the chunk is, what is wrong and what it held."""
        held = (
            "an unknown number of messages"
            if self.messages is None
            else (f"{self.messages} messages")
        )
        return (
            f"chunk at byte {self.offset} ({held}, log times {self.start_ns} to "
            f"{self.end_ns} ns) {self.problem}"
        )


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
    #: The file is no MCAP file at all (``start_problem``), so nothing in it can be read.
    not_mcap: bool = False
    chunks: int = 0
    #: Chunks skipped because they fail their CRC or do not decompress.
    damaged: list[DamagedChunk] = field(default_factory=list)
    #: Only messages of these topics are yielded (None: all); others are not even copied.
    topics: frozenset[str] | None = None
    _skip: set[int] = field(default_factory=set)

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
            yield from self._walk(stream, os.fstat(stream.fileno()).st_size)

    def _walk(self, stream: BinaryIO, end: int) -> Iterator[tuple[int, int, int, int, bytes]]:
        pos = len(MAGIC)
        try:
            while pos + 9 <= end:
                opcode, length = _RECORD.unpack(stream.read(9))
                body = pos + 9
                if body + length > end:
                    self.problem = (
                        f"truncated at byte {pos}: record 0x{opcode:02x} of {length} bytes "
                        f"runs past the end ({end} bytes)"
                    )
                    return
                if opcode not in _READ:
                    stream.seek(length, os.SEEK_CUR)
                    pos = body + length
                    continue
                record = memoryview(stream.read(length))
                if len(record) < length:
                    self.problem = f"truncated at byte {pos}: the file shrank while it was read"
                    return
                pos = body + length
                if opcode == OP_CHUNK:
                    inner = self._chunk(record, body - 9)
                    if inner is None:
                        continue
                    self.chunks += 1
                    yield from self._chunk_records(inner)
                elif opcode == OP_MESSAGE:
                    if _U16.unpack_from(record, 0)[0] not in self._skip:
                        yield _message(record)
                elif opcode == OP_FOOTER:
                    self.complete = stream.read(len(MAGIC)) == MAGIC
                    if not self.complete:
                        self.problem = "the footer is not followed by the closing magic"
                    return
                else:
                    self._record(opcode, record)
            self.problem = f"truncated at byte {pos}: no footer (the writer did not finish)"
        except (struct.error, UnicodeDecodeError, IndexError) as error:
            self.problem = f"a malformed record near byte {pos}: {error}"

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
