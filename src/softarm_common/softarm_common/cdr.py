"""Numbers read straight from the CDR bytes of messages that begin with a header.

``PressureCommand``, ``ValveState`` and ``PoseStamped`` all begin with a
``std_msgs/Header`` followed by float64s. Reading those bytes directly gives the
stamp and the numbers without building the message's Python objects: bags of
hundreds of thousands of messages, and subscriptions at the mocap's rate, read them
so. No ROS import: this works on bytes from a bag or from a raw subscription.
"""

from __future__ import annotations

import struct

from softarm_common.errors import SoftarmError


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
    return sec * 1_000_000_000 + nanosec, _unpack(f"{count}d", data, 4 + body)


def time_of(data: bytes) -> int:
    """The time (ns) of a message that is one ``builtin_interfaces/Time`` (``/clock``)."""
    sec, nanosec = _unpack("iI", data, 4)
    return sec * 1_000_000_000 + nanosec
