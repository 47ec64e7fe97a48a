"""A rosbag2 (Jazzy, version 9) MCAP bag writer that a crash cannot ruin.

What it does that ``ros2 bag record`` is known not to:
- ``flush()`` (the recorder calls it every ``chunk_flush_s``) closes the open chunk
  and fsyncs, so a kill -9 or a power loss loses at most that one chunk, and
  ``recover`` rebuilds the rest;
- ``metadata.yaml`` is written when the bag opens and rewritten at every split and
  at close, so a bag is never without one;
- a split closes the finished file completely (summary, indexes, metadata record)
  before the next one opens, and no message is dropped in between;
- a full disk or an unwritable path raises ``BagWriteError`` naming the file.

Messages are raw CDR bytes, stored as they came. Each file has the ``ros2``
profile, one schema per type (ros2msg text with its dependencies) and one channel
per topic with ``offered_qos_profiles`` and ``topic_type_hash`` metadata, message
indexes, a summary, and a ``rosbag2`` metadata record holding ``metadata.yaml``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType, Writer

from softarm_bag.metadata import (
    BagMetadata,
    BagWriteError,
    FileInfo,
    TopicInfo,
    write_error,
)
from softarm_bag.msgdefs import message_definition, type_hash
from softarm_common.qos import dump_qos

COMPRESSIONS = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD}
LIBRARY = "softarm recorder (mcap-python)"
#: Name of the metadata record each file starts with: ``custom_data`` as the file opened
#: (the arm record), so ``recover`` has it even when a crash took ``metadata.yaml`` and
#: the file's closing ``rosbag2`` record. Each ``flush`` that finds ``custom_data``
#: changed (the recorder's loss counts) writes it again, so a crash loses no more of it
#: than of the messages.
CUSTOM_DATA_RECORD = "softarm_custom_data"


class _OpenFile:
    """The ``.mcap`` file being written."""

    def __init__(
        self,
        path: Path,
        compression: CompressionType,
        chunk_size: int,
        custom_data: dict[str, str],
    ) -> None:
        self.path = path
        try:
            self.stream: IO[bytes] = path.open("xb")
        except OSError as error:
            raise write_error(path, error) from error
        self.writer = Writer(self.stream, chunk_size=chunk_size, compression=compression)
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.pending = 0
        self.info = FileInfo(path.name)
        #: ``custom_data`` as this file's last ``CUSTOM_DATA_RECORD`` holds it.
        self.recorded: dict[str, str] = {}
        try:
            self.writer.start(profile="ros2", library=LIBRARY)
            self.record(custom_data)
        except OSError as error:
            raise write_error(path, error) from error

    def record(self, custom_data: dict[str, str]) -> None:
        """Write ``custom_data`` as a ``CUSTOM_DATA_RECORD`` unless the file has it already."""
        if custom_data and custom_data != self.recorded:
            self.writer.add_metadata(CUSTOM_DATA_RECORD, dict(custom_data))
            self.recorded = dict(custom_data)

    @property
    def size(self) -> int:
        """Bytes written so far, counting the open chunk's messages."""
        return self.stream.tell() + self.pending


class BagWriter:
    """Write raw messages into a bag directory; ``close()`` finishes it."""

    def __init__(
        self,
        path: str | Path,
        *,
        split_size_bytes: int = 0,
        split_duration_ns: int = 0,
        compression: str = "none",
        chunk_size: int = 1 << 20,
        custom_data: dict[str, str] | None = None,
    ) -> None:
        """Create the bag directory ``path`` (it must not exist or be empty)."""
        self.path = Path(path)
        if compression not in COMPRESSIONS:
            raise BagWriteError(
                f"bag {self.path}: compression {compression!r}, allowed {sorted(COMPRESSIONS)}"
            )
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagWriteError(f"bag {self.path} already exists: choose another name")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise write_error(self.path, error) from error
        self.split_size_bytes = split_size_bytes
        self.split_duration_ns = split_duration_ns
        self._compression = COMPRESSIONS[compression]
        self._chunk_size = chunk_size
        self.metadata = BagMetadata(custom_data=dict(custom_data or {}))
        self._file: _OpenFile | None = None
        self._open_next()

    @property
    def custom_data(self) -> dict[str, str]:
        """``custom_data`` of ``metadata.yaml``: set entries before a split or ``close()``."""
        return self.metadata.custom_data

    @property
    def files(self) -> list[Path]:
        """The bag's ``.mcap`` files so far."""
        return [self.path / f.path for f in self.metadata.files]

    def add_topic(self, topic: TopicInfo) -> None:
        """Register ``topic`` (its schema and channel); needed before writing to it."""
        if not topic.type_hash:
            topic.type_hash = type_hash(topic.msgtype)
        message_definition(topic.msgtype)  # fail now, naming the type, not mid-recording
        self.metadata.topics[topic.name] = topic
        self.metadata.counts.setdefault(topic.name, 0)
        if self._file is not None:
            self._register(self._file, topic)

    def write(
        self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int, sequence: int = 0
    ) -> None:
        """Write one message's serialized bytes to ``topic``."""
        current = self._current()
        if self._split_due(current, log_time_ns):
            self._finish_file()
            current = self._open_next()
        try:
            current.writer.add_message(
                current.channels[topic], log_time_ns, data, publish_time_ns, sequence
            )
        except KeyError:
            raise BagWriteError(
                f"bag {self.path}: topic {topic!r} was not added (add_topic first)"
            ) from None
        except OSError as error:
            raise write_error(current.path, error) from error
        current.pending += len(data) + 31
        current.info.add(log_time_ns)
        self.metadata.counts[topic] += 1

    def flush(self) -> None:
        """Close the open chunk and make everything written so far durable (fsync).

        ``custom_data`` changed since the file last recorded it is recorded again.
        """
        current = self._current()
        try:
            current.record(self.metadata.custom_data)
            current.writer.flush()
            os.fsync(current.stream.fileno())
        except OSError as error:
            raise write_error(current.path, error) from error
        current.pending = 0

    def close(self) -> BagMetadata:
        """Finish the open file and write the final ``metadata.yaml``; return the metadata."""
        if self._file is not None:
            self._finish_file()
        return self.metadata

    def _current(self) -> _OpenFile:
        if self._file is None:
            raise BagWriteError(f"bag {self.path} is closed")
        return self._file

    def _split_due(self, current: _OpenFile, log_time_ns: int) -> bool:
        if not current.info.message_count:
            return False
        if self.split_size_bytes and current.size >= self.split_size_bytes:
            return True
        return bool(
            self.split_duration_ns
            and log_time_ns - current.info.start_ns >= self.split_duration_ns
        )

    def _open_next(self) -> _OpenFile:
        index = len(self.metadata.files)
        opened = _OpenFile(
            self.path / f"{self.path.name}_{index}.mcap",
            self._compression,
            self._chunk_size,
            self.metadata.custom_data,
        )
        self.metadata.files.append(opened.info)
        for topic in self.metadata.topics.values():
            self._register(opened, topic)
        self._file = opened
        self.metadata.write(self.path)
        return opened

    def _register(self, current: _OpenFile, topic: TopicInfo) -> None:
        if topic.name in current.channels:
            return
        schema = current.schemas.get(topic.msgtype)
        if schema is None:
            schema = current.writer.register_schema(
                topic.msgtype, "ros2msg", message_definition(topic.msgtype).encode()
            )
            current.schemas[topic.msgtype] = schema
        current.channels[topic.name] = current.writer.register_channel(
            topic.name,
            "cdr",
            schema,
            {
                "offered_qos_profiles": dump_qos(topic.offered_qos),
                "topic_type_hash": topic.type_hash,
            },
        )

    def _finish_file(self) -> None:
        current = self._current()
        self._file = None
        try:
            current.writer.add_metadata(
                "rosbag2", {"serialized_metadata": self.metadata.to_yaml()}
            )
            current.writer.finish()
            current.stream.flush()
            os.fsync(current.stream.fileno())
            current.stream.close()
        except OSError as error:
            raise write_error(current.path, error) from error
        self.metadata.write(self.path)
