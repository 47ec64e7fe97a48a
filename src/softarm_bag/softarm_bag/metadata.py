"""rosbag2's ``metadata.yaml`` (version 9).

The offered QoS profiles it records are ``softarm_common.qos``'s (``qos_profile``).

``BagMetadata`` is what ``metadata.yaml`` says about a bag: files, topics with
counts, times and ``custom_data``. It is built by the writer as it goes (and
rewritten at every split), and rebuilt from the ``.mcap`` files by ``recover``.
"""

from __future__ import annotations

import errno
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from softarm_bag.mcapscan import BagError

VERSION = 9
#: The oldest metadata version read (rosbag2 Foxy wrote 4; only MCAP bags are read).
OLDEST_VERSION = 1
METADATA_FILE = "metadata.yaml"


class BagWriteError(BagError, OSError):
    """Writing a bag failed (full disk, unwritable path); the message names the file."""


@dataclass
class TopicInfo:
    """A recorded topic: name, type, its publishers' offered QoS and the type hash."""

    name: str
    msgtype: str
    offered_qos: list[dict[str, Any]] = field(default_factory=list)
    type_hash: str = ""
    serialization_format: str = "cdr"


@dataclass
class FileInfo:
    """One ``.mcap`` file of a bag: its messages' count and time span (log time)."""

    path: str
    start_ns: int = 0
    end_ns: int = 0
    message_count: int = 0

    def add(self, log_time_ns: int) -> None:
        """Count one message logged at ``log_time_ns``."""
        if self.message_count == 0 or log_time_ns < self.start_ns:
            self.start_ns = log_time_ns
        self.end_ns = max(self.end_ns, log_time_ns)
        self.message_count += 1


@dataclass
class BagMetadata:
    """What ``metadata.yaml`` holds."""

    topics: dict[str, TopicInfo] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)
    files: list[FileInfo] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = "jazzy"
    #: What the file says of its storage (a bag we write: mcap, version 9, uncompressed).
    storage_identifier: str = "mcap"
    version: int | None = VERSION
    compression_format: str = ""
    compression_mode: str = ""

    @property
    def message_count(self) -> int:
        """Messages in all files."""
        return sum(f.message_count for f in self.files)

    @property
    def start_ns(self) -> int:
        """Log time of the first message (0 when there is none)."""
        starts = [f.start_ns for f in self.files if f.message_count]
        return min(starts) if starts else 0

    @property
    def end_ns(self) -> int:
        """Log time of the last message (0 when there is none)."""
        ends = [f.end_ns for f in self.files if f.message_count]
        return max(ends) if ends else 0

    def to_dict(self) -> dict[str, Any]:
        """Return the ``rosbag2_bagfile_information`` mapping."""
        return {
            "rosbag2_bagfile_information": {
                "version": self.version,
                "storage_identifier": self.storage_identifier,
                "duration": {"nanoseconds": self.end_ns - self.start_ns},
                "starting_time": {"nanoseconds_since_epoch": self.start_ns},
                "message_count": self.message_count,
                "topics_with_message_count": [
                    {
                        "topic_metadata": {
                            "name": t.name,
                            "type": t.msgtype,
                            "serialization_format": t.serialization_format,
                            "offered_qos_profiles": t.offered_qos,
                            "type_description_hash": t.type_hash,
                        },
                        "message_count": self.counts.get(t.name, 0),
                    }
                    for t in self.topics.values()
                ],
                "compression_format": self.compression_format,
                "compression_mode": self.compression_mode,
                "relative_file_paths": [f.path for f in self.files],
                "files": [
                    {
                        "path": f.path,
                        "starting_time": {"nanoseconds_since_epoch": f.start_ns},
                        "duration": {"nanoseconds": f.end_ns - f.start_ns},
                        "message_count": f.message_count,
                    }
                    for f in self.files
                ],
                "custom_data": dict(self.custom_data),
                "ros_distro": self.ros_distro,
            }
        }

    def to_yaml(self) -> str:
        """Return the text of ``metadata.yaml``."""
        return yaml.safe_dump(self.to_dict(), default_flow_style=False, sort_keys=False)

    def write(self, directory: Path) -> Path:
        """Write ``metadata.yaml`` into ``directory`` atomically (temporary file, rename)."""
        path = directory / METADATA_FILE
        tmp = path.with_name(METADATA_FILE + ".tmp")
        try:
            with tmp.open("w") as stream:
                stream.write(self.to_yaml())
                stream.flush()
                os.fsync(stream.fileno())
            tmp.replace(path)
        except OSError as error:
            raise write_error(path, error) from error
        return path

    def file_paths(self, directory: Path) -> list[Path]:
        """The bag's files, exactly those listed, in order (``BagError`` naming the problem).

        A bag is the files its ``metadata.yaml`` lists: each must be a file name in
        ``directory`` (no path leading outside it, absolute or through ``..`` or a
        symbolic link) and exist, and an ``.mcap`` file in ``directory`` that it does
        not list is an error naming it, never read as part of the bag.
        """
        where = directory / METADATA_FILE
        if not self.files:
            raise BagError(f"{where} lists no file (neither files nor relative_file_paths)")
        root = directory.resolve()
        paths = []
        for info in self.files:
            name = Path(info.path)
            inside = not name.is_absolute() and ".." not in name.parts
            if not inside or (directory / name).resolve().parent != root:
                raise BagError(
                    f"{where} lists file {info.path!r}, which is not a file name in the bag "
                    f"directory {directory}: refusing to follow it outside the bag"
                )
            path = directory / name
            if not path.is_file():
                raise BagError(f"{where} lists {info.path}, which is missing from {directory}")
            paths.append(path)
        strays = sorted(set(directory.glob("*.mcap")) - set(paths))
        if strays:
            raise BagError(
                f"{directory} holds {', '.join(p.name for p in strays)}, which {METADATA_FILE} "
                f"does not list (it lists {', '.join(p.name for p in paths)}): a bag is the "
                "files its metadata lists; move the stray file out of the bag directory"
            )
        return paths

    @classmethod
    def read(cls, directory: Path) -> BagMetadata:
        """Read ``directory/metadata.yaml`` (raises ``BagError`` naming the file).

        The storage must be ``mcap`` and the version a whole number from
        ``OLDEST_VERSION`` to ``VERSION``;
        without ``files`` (older versions) the file list is ``relative_file_paths``.
        """
        path = directory / METADATA_FILE
        try:
            text = path.read_text()
        except OSError as error:
            raise BagError(f"cannot read {path}: {error.strerror}") from error
        except UnicodeDecodeError as error:
            raise BagError(f"{path} is not rosbag2 metadata: not text ({error})") from None
        return cls.parse(text, path)

    @classmethod
    def parse(cls, text: str, path: Path) -> BagMetadata:
        """Read the text of a ``metadata.yaml`` (or a ``rosbag2`` record) found at ``path``."""
        try:
            document = yaml.safe_load(text)
            if not isinstance(document, dict) or not isinstance(
                document.get("rosbag2_bagfile_information"), dict
            ):
                raise BagError(f"{path} is not rosbag2 metadata: no rosbag2_bagfile_information")
            info = document["rosbag2_bagfile_information"]
            storage = str(info.get("storage_identifier", ""))
            if storage != "mcap":
                raise BagError(f"{path}: storage {storage!r}; only 'mcap' bags are read here")
            version = _version(path, info.get("version"))
            topics = {}
            counts = {}
            for entry in info.get("topics_with_message_count") or []:
                meta = entry["topic_metadata"]
                qos = meta.get("offered_qos_profiles") or []
                if isinstance(qos, str):
                    qos = yaml.safe_load(qos) or []
                topics[meta["name"]] = TopicInfo(
                    name=meta["name"],
                    msgtype=meta["type"],
                    offered_qos=qos,
                    type_hash=meta.get("type_description_hash", ""),
                    serialization_format=meta.get("serialization_format", "cdr"),
                )
                counts[meta["name"]] = int(entry.get("message_count", 0))
            files = [
                FileInfo(
                    path=str(f["path"]),
                    start_ns=int(f["starting_time"]["nanoseconds_since_epoch"]),
                    end_ns=int(f["starting_time"]["nanoseconds_since_epoch"])
                    + int(f["duration"]["nanoseconds"]),
                    message_count=int(f["message_count"]),
                )
                for f in info.get("files") or []
            ] or [FileInfo(path=str(p)) for p in info.get("relative_file_paths") or []]
            return cls(
                topics=topics,
                counts=counts,
                files=files,
                custom_data={str(k): str(v) for k, v in (info.get("custom_data") or {}).items()},
                ros_distro=str(info.get("ros_distro", "")),
                storage_identifier=storage,
                version=version,
                compression_format=str(info.get("compression_format") or ""),
                compression_mode=str(info.get("compression_mode") or "").lower(),
            )
        except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as error:
            raise BagError(f"{path} is not rosbag2 metadata: {error!r}") from error


def _version(path: Path, value: Any) -> int:
    """The metadata version, checked: a whole number this code reads."""
    if not isinstance(value, int) or isinstance(value, bool):
        raise BagError(
            f"{path}: version {value!r} is not a rosbag2 metadata version (a whole number "
            f"{OLDEST_VERSION} to {VERSION})"
        )
    if not OLDEST_VERSION <= value <= VERSION:
        raise BagError(
            f"{path}: metadata version {value}; this code reads versions {OLDEST_VERSION} to "
            f"{VERSION} (rosbag2 Jazzy writes {VERSION})"
        )
    return value


def write_error(path: Path, error: OSError) -> BagError:
    """Return the ``BagError`` that explains an ``OSError`` writing ``path``."""
    if error.errno == errno.ENOSPC:
        reason = "the disk is full"
    elif error.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        reason = "permission denied (not writable)"
    else:
        reason = error.strerror or str(error)
    return BagWriteError(f"cannot write bag file {path}: {reason}")
