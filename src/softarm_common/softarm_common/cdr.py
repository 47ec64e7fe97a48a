"""CDR bytes of messages that begin with a header, read and written directly.

``PressureCommand``, ``ValveState`` and ``PoseStamped`` all begin with a
``std_msgs/Header`` followed by float64s. Reading those bytes directly gives the
stamp and the numbers without building the message's Python objects: bags of
hundreds of thousands of messages, and subscriptions at the mocap's rate, read them
so. Writing them directly is what the nodes that publish poses and valve states
hundreds of times a second do: ``Publisher.publish`` takes the bytes as they are,
where a Python message would first be converted field by field (12 us a
``PoseStamped`` here, against 5 us for the bytes). No ROS import: this works on bytes
from a bag or for a raw publisher. Written bytes are plain little-endian CDR, the
encoding rmw serializes to (tested against rclpy's own serialization).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from softarm_common.errors import SoftarmError

NS_PER_S = 1_000_000_000
#: The encapsulation of plain CDR, little-endian (what the written bytes use).
_CDR_LE = b"\x00\x01\x00\x00"


class CdrError(SoftarmError):
    """Bytes too short for the message type they were read as."""


def _unpack(fmt: str, data: bytes, offset: int) -> tuple:
    """``fmt`` (no byte order) unpacked at ``offset``, in the message's byte order."""
    try:
        endian = "<" if data[1] == 1 else ">"
        return struct.unpack_from(endian + fmt, data, offset)
    except (struct.error, IndexError) as error:
        raise CdrError(f"a message too short for its type: {error}") from error


def header_end(data: bytes) -> tuple[str, int]:
    """The byte order (a ``struct`` prefix) and the offset of what follows the header.

    The offset counts, as CDR does, from after the 4-byte encapsulation.
    """
    (length,) = _unpack("I", data, 12)
    return ("<" if data[1] == 1 else ">"), 12 + length


def header_and_doubles(data: bytes, count: int) -> tuple[int, tuple[float, ...]]:
    """The header stamp (ns since the epoch) and the first ``count`` float64s after it."""
    sec, nanosec, length = _unpack("iII", data, 4)
    body = 12 + length
    body += -body % 8  # float64s align to 8
    return sec * NS_PER_S + nanosec, _unpack(f"{count}d", data, 4 + body)


def headers_and_doubles(messages: Sequence[bytes], count: int) -> tuple[np.ndarray, np.ndarray]:
    """``header_and_doubles`` of many messages at once: stamps (n,) ns and values (n, count).

    Messages of one stream share their layout (byte order, frame name length, size), so
    they are read as the columns of one array; a batch that does not is read one
    message at a time, with the same results and errors.
    """
    n = len(messages)
    size = len(messages[0]) if n else 0
    if n and all(len(m) == size for m in messages) and size >= 16:
        rows = np.frombuffer(b"".join(messages), dtype=np.uint8).reshape(n, size)
        length = rows[:, 12:16].copy().view("<u4")[:, 0]
        start = 4 + 12 + int(length[0])
        start += -(start - 4) % 8
        if (rows[:, 1] == 1).all() and (length == length[0]).all() and start + 8 * count <= size:
            sec = rows[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
            nanosec = rows[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
            values = rows[:, start : start + 8 * count].copy().view("<f8")
            return sec * NS_PER_S + nanosec, values
    stamps = np.empty(n, dtype=np.int64)
    values = np.empty((n, count))
    for i, data in enumerate(messages):
        stamps[i], values[i] = header_and_doubles(data, count)
    return stamps, values


def time_of(data: bytes) -> int:
    """The time (ns) of a message that is one ``builtin_interfaces/Time`` (``/clock``)."""
    sec, nanosec = _unpack("iI", data, 4)
    return sec * NS_PER_S + nanosec


class ValveStateFields(NamedTuple):
    """The fields of one ``softarm_msgs/ValveState`` (its frame aside)."""

    stamp_ns: int
    commanded_kpa: tuple[float, ...]
    measured_kpa: tuple[float, ...]
    enabled: bool
    status: int
    detail: str


def valve_state(data: bytes) -> ValveStateFields:
    """Read a ``ValveState``: stamp, 12 float64s, ``enabled``, ``status`` and ``detail``."""
    stamp_ns, values = header_and_doubles(data, 12)
    _, body = header_end(data)
    flags = 4 + body + (-body % 8) + 12 * 8  # the bool and the uint8 after the float64s
    enabled, status, length = _unpack("?B2xI", data, flags)
    text = data[flags + 8 : flags + 8 + length]
    if len(text) != length or length == 0:
        raise CdrError(f"a valve_state too short for its type: detail of {length} bytes cut")
    try:
        detail = text[:-1].decode("utf-8")
    except UnicodeDecodeError as error:
        raise CdrError(f"a valve_state whose detail is not UTF-8: {error}") from error
    return ValveStateFields(stamp_ns, values[:6], values[6:], enabled, status, detail)


class StampedWriter:
    """Bytes of a message of a header in ``frame_id`` followed by ``doubles`` float64s.

    ``PoseStamped`` is 7 (position, orientation x, y, z, w); ``ValveState`` starts with
    12 (``valve_state`` adds the rest). The layout for the frame is worked out once.
    """

    def __init__(self, frame_id: str, doubles: int) -> None:
        self._frame = frame_id.encode("utf-8") + b"\0"
        pad = -(12 + len(self._frame)) % 8  # float64s align to 8, counted after the encapsulation
        self._struct = struct.Struct(f"<4siII{len(self._frame)}s{pad}x{doubles}d")

    def pack(self, stamp_ns: int, values: Sequence[float]) -> bytes:
        """The message stamped ``stamp_ns`` (ns since the epoch) holding ``values``."""
        sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
        return self._struct.pack(_CDR_LE, sec, nanosec, len(self._frame), self._frame, *values)


class PoseWriter(StampedWriter):
    """``geometry_msgs/PoseStamped`` bytes in one frame."""

    def __init__(self, frame_id: str) -> None:
        super().__init__(frame_id, 7)

    def of(
        self, position: Sequence[float], orientation_xyzw: Sequence[float], stamp_ns: int
    ) -> bytes:
        """The pose (m; x, y, z, w) stamped ``stamp_ns``."""
        return self.pack(stamp_ns, (*position, *orientation_xyzw))


class ValveStateWriter(StampedWriter):
    """``softarm_msgs/ValveState`` bytes in one frame."""

    def __init__(self, frame_id: str) -> None:
        super().__init__(frame_id, 12)

    def of(
        self,
        stamp_ns: int,
        commanded_kpa: Sequence[float],
        measured_kpa: Sequence[float],
        *,
        enabled: bool,
        status: int,
        detail: str,
    ) -> bytes:
        """The state stamped ``stamp_ns``: six commanded and six measured kPa, and why."""
        head = self.pack(stamp_ns, (*commanded_kpa, *measured_kpa))
        text = detail.encode("utf-8") + b"\0"
        # bool and uint8, then the string's length at a multiple of 4 (head - 4 is one of 8).
        return head + struct.pack(f"<?B2xI{len(text)}s", enabled, status, len(text), text)


def clock_bytes(stamp_ns: int) -> bytes:
    """``rosgraph_msgs/Clock`` bytes (one ``builtin_interfaces/Time``)."""
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return struct.pack("<4siI", _CDR_LE, sec, nanosec)
