"""Reading bags: raw messages from a bag directory or a lone ``.mcap`` file.

``read_messages`` streams every message, in file order, as
``(topic, msgtype, log_time_ns, publish_time_ns, data)`` with the raw CDR bytes.
It reads files that a crash truncated: the whole chunks are read and a
``TruncatedBagWarning`` names the file and where it ends (``strict=True`` makes
that a ``TruncatedBagError`` instead).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import NamedTuple

from softarm_bag.mcapscan import BagError, McapScan
from softarm_bag.metadata import METADATA_FILE, BagMetadata


class TruncatedBagError(BagError):
    """A bag file ends early (its writer was killed): run ``bag_recover`` on it."""


class TruncatedBagWarning(UserWarning):
    """A bag file ended early; its whole chunks were read."""


class RawMessage(NamedTuple):
    """One stored message."""

    topic: str
    msgtype: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def bag_files(bag: str | Path) -> list[Path]:
    """Return the ``.mcap`` files of a bag directory in order, or ``[bag]`` for a file."""
    path = Path(bag)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise BagError(f"bag {path} does not exist")
    listed: list[Path] = []
    if (path / METADATA_FILE).is_file():
        listed = [path / f.path for f in BagMetadata.read(path).files]
    found = sorted(path.glob("*.mcap"), key=_file_index)
    files = [f for f in listed if f.exists()] + [f for f in found if f not in listed]
    if not files:
        raise BagError(f"bag {path} holds no .mcap file")
    return files


def _file_index(path: Path) -> tuple[int, str]:
    stem = path.stem.rpartition("_")[2]
    return (int(stem) if stem.isdigit() else -1, path.name)


def read_messages(
    bag: str | Path, topics: Iterable[str] | None = None, *, strict: bool = False
) -> Iterator[RawMessage]:
    """Yield the messages of ``bag`` (a directory or an ``.mcap`` file), in file order.

    ``topics`` limits them to those topic names. A truncated file warns (or raises
    with ``strict``), naming it; a file that is no MCAP at all always raises.
    """
    wanted = frozenset(topics) if topics is not None else None
    for path in bag_files(bag):
        scan = McapScan(path, topics=wanted)
        for channel_id, _seq, log_time, publish_time, data in scan.messages():
            channel = scan.channels.get(channel_id)
            if channel is None:
                raise BagError(f"{path}: a message on channel {channel_id}, which has no record")
            schema = scan.schemas.get(channel.schema_id)
            yield RawMessage(
                channel.topic, schema.name if schema else "", log_time, publish_time, data
            )
        check_scan(scan, strict)


def check_scan(scan: McapScan, strict: bool) -> None:
    """Raise or warn for a scan that did not reach a complete end."""
    if scan.complete:
        return
    if scan.not_mcap:
        raise BagError(f"{scan.path}: {scan.problem}")
    text = f"{scan.path} is truncated ({scan.problem}); read its {scan.chunks} whole chunks"
    if strict:
        raise TruncatedBagError(text + "; run bag_recover on the bag")
    warnings.warn(text, TruncatedBagWarning, stacklevel=3)


def bag_topics(bag: str | Path) -> dict[str, str]:
    """Return ``{topic: msgtype}`` of every channel in the bag's files."""
    found: dict[str, str] = {}
    for path in bag_files(bag):
        scan = McapScan(path, topics=frozenset())
        for _ in scan.messages():
            pass
        for channel in scan.channels.values():
            schema = scan.schemas.get(channel.schema_id)
            found.setdefault(channel.topic, schema.name if schema else "")
    return found
