"""Reading bags: raw messages from a bag directory or a lone ``.mcap`` file.

``read_messages`` streams every message, in file order, as
``(topic, msgtype, log_time_ns, publish_time_ns, data)`` with the raw CDR bytes.
It reads files that a crash truncated: the whole chunks are read and a
``TruncatedBagWarning`` names the file and where it ends (``strict=True`` makes
that a ``TruncatedBagError`` instead). A chunk that fails its CRC is skipped with a
``DamagedBagWarning`` naming it (``strict=True``: a ``DamagedBagError``), and so are
the bytes ``McapScan`` skips at a corrupted record header of a file whose summary
says where to go on. A bag directory is exactly the files its ``metadata.yaml``
lists (``bag_files``).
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


class DamagedBagError(BagError):
    """A chunk of a bag file fails its CRC: run ``bag_recover`` to keep the rest."""


class DamagedBagWarning(UserWarning):
    """A chunk of a bag file fails its CRC; it was skipped and the rest read."""


class RawMessage(NamedTuple):
    """One stored message."""

    topic: str
    msgtype: str
    log_time_ns: int
    publish_time_ns: int
    data: bytes


def bag_files(bag: str | Path) -> list[Path]:
    """Return the ``.mcap`` files of a bag directory in order, or ``[bag]`` for a file.

    A directory's files are exactly those its ``metadata.yaml`` lists
    (``BagMetadata.file_paths``: a stray ``.mcap``, a missing file or a path outside
    the directory is a ``BagError`` naming it); without ``metadata.yaml`` it is not a
    finished bag (``bag_recover`` rebuilds one).
    """
    path = Path(bag)
    if path.is_file():
        if path.name == METADATA_FILE:
            return bag_files(path.parent)
        return [path]
    if not path.is_dir():
        raise BagError(f"bag {path} does not exist")
    if not (path / METADATA_FILE).is_file():
        found = sorted(p.name for p in path.glob("*.mcap"))
        raise BagError(
            f"bag {path} has no {METADATA_FILE}"
            + (
                f" (it holds {', '.join(found)}): run bag_recover on it to rebuild the metadata"
                if found
                else " and no .mcap file: not a rosbag2 bag"
            )
        )
    return BagMetadata.read(path).file_paths(path)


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
                raise BagError(
                    f"{path}: a message on channel {channel_id}, which has no record (it was "
                    "likely in a damaged chunk): run bag_recover on the bag to keep every "
                    "message it can name"
                )
            schema = scan.schemas.get(channel.schema_id)
            yield RawMessage(
                channel.topic, schema.name if schema else "", log_time, publish_time, data
            )
        check_scan(scan, strict)


def check_scan(scan: McapScan, strict: bool) -> None:
    """Raise or warn for a scan that did not reach a complete end or skipped a chunk."""
    if scan.not_mcap:
        raise BagError(f"{scan.path}: {scan.problem}")
    if scan.damaged:
        damage = "; ".join(chunk.describe() for chunk in scan.damaged[:3])
        more = len(scan.damaged) - 3
        text = f"{scan.path}: {len(scan.damaged)} damaged chunk(s) skipped: {damage}" + (
            f" and {more} more" if more > 0 else ""
        )
        if strict:
            raise DamagedBagError(text + "; run bag_recover on the bag to keep the rest")
        warnings.warn(text, DamagedBagWarning, stacklevel=3)
    if scan.complete:
        return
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
