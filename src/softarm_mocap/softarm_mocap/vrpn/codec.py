"""The VRPN wire format: cookie, message header, descriptions, tracker Pos_Quat bodies.

VRPN (the Virtual Reality Peripheral Network) speaks big-endian over TCP. After
both ends exchange a 24-byte cookie, every message is a 24-byte header
(``len, tv_sec, tv_usec, sender_id, type_id`` as int32 and ``seq`` as uint32)
followed by a body padded with NUL bytes to a multiple of 8; ``len`` counts the
header and the unpadded body. Sender and type ids are chosen by the sending end
and are valid on that one connection only, so a receiver learns them from the
description messages (type -1 for a sender, -2 for a type) and maps them.

``Decoder`` turns an arbitrary sequence of byte chunks (a read may hold part of
one message or several) into events. It keeps going past a message whose body
it cannot use (counted in ``rejected``) or whose type it does not know (counted
in ``unknown``); it raises ``VrpnProtocolError`` only when the stream itself
cannot be VRPN (a wrong cookie, a length no VRPN message can have).
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from softarm_common.errors import SoftarmError

#: What a VRPN 07.35 end sends first: the magic, two spaces, the remote log mode.
COOKIE_MAGIC = b"vrpn: ver. 07.35"
#: Any peer whose cookie starts with this speaks a compatible protocol.
COOKIE_PREFIX = b"vrpn: ver. 07."
COOKIE_SIZE = 24
#: The port a VRPN server listens on unless told otherwise.
DEFAULT_PORT = 3883
HEADER_SIZE = 24
ALIGN = 8

SENDER_DESCRIPTION = -1
TYPE_DESCRIPTION = -2
UDP_DESCRIPTION = -3
LOG_DESCRIPTION = -4
DISCONNECT_MESSAGE = -5

POS_QUAT_TYPE = "vrpn_Tracker Pos_Quat"
PING_TYPE = "vrpn_Base ping_message"
PONG_TYPE = "vrpn_Base pong_message"

#: The largest message this decoder accepts; VRPN's own TCP buffer is 64000 bytes.
MAX_MESSAGE_SIZE = 1 << 20
#: The longest sender or type name VRPN allows (vrpn_CNAME_LENGTH).
MAX_NAME_LENGTH = 100

_HEADER = struct.Struct(">iiiiiI")
_NAME_LENGTH = struct.Struct(">i")
_POS_QUAT = struct.Struct(">ii7d")
POS_QUAT_SIZE = _POS_QUAT.size


class VrpnProtocolError(SoftarmError):
    """The peer does not speak VRPN (or the byte stream is broken beyond recovery)."""


class Header(NamedTuple):
    """One message header; ``length`` counts header plus unpadded body."""

    length: int
    tv_sec: int
    tv_usec: int
    sender_id: int
    type_id: int
    seq: int

    @property
    def time_s(self) -> float:
        """The sender's wall-clock time of the message, in seconds."""
        return self.tv_sec + self.tv_usec * 1e-6


class PosQuat(NamedTuple):
    """A tracker's ``Pos_Quat`` report: position and orientation (x, y, z, w)."""

    sensor: int
    position: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float]


class TrackerReport(NamedTuple):
    """A decoded ``Pos_Quat`` report with its sender's name and the server's time."""

    sender: str
    sensor: int
    position: tuple[float, float, float]
    orientation_xyzw: tuple[float, float, float, float]
    server_time_s: float
    seq: int


class Described(NamedTuple):
    """The peer named one of its ids: ``kind`` is ``"sender"`` or ``"type"``."""

    kind: str
    id: int
    name: str


class Message(NamedTuple):
    """A described message of a type this decoder does not interpret (a ping, say)."""

    sender: str
    type: str
    header: Header
    body: bytes


class Disconnect(NamedTuple):
    """The peer announced that it is closing the connection."""

    header: Header


Event = TrackerReport | Described | Message | Disconnect


def padded(length: int) -> int:
    """Return ``length`` rounded up to VRPN's 8-byte alignment."""
    return (length + ALIGN - 1) // ALIGN * ALIGN


def sender_name(tracker: str) -> str:
    """Return the sender name of a tracker address: ``Tip@host`` and ``Tip`` give ``Tip``.

    XINGYING names each tracker after its rigid body; a VRPN client addresses it
    as ``Name@host`` while the messages carry only ``Name``.
    """
    return tracker.split("@", 1)[0]


def pack_cookie(log_mode: int = 0) -> bytes:
    """Return the 24-byte cookie a VRPN 07.35 end sends when a connection opens."""
    if not 0 <= log_mode <= 9:
        raise ValueError(f"log_mode must be 0..9, got {log_mode}")
    return (COOKIE_MAGIC + b"  " + str(log_mode).encode()).ljust(COOKIE_SIZE, b"\0")


def check_cookie(cookie: bytes) -> str:
    """Return the version in ``cookie`` (e.g. ``"07.35"``) or raise ``VrpnProtocolError``."""
    if len(cookie) < COOKIE_SIZE:
        raise VrpnProtocolError(
            f"VRPN cookie is {COOKIE_SIZE} bytes, got {len(cookie)}: {bytes(cookie)!r}"
        )
    if not bytes(cookie[: len(COOKIE_PREFIX)]) == COOKIE_PREFIX:
        raise VrpnProtocolError(
            f"peer is not a VRPN 07.x server: expected a cookie starting with "
            f"{COOKIE_PREFIX.decode()!r}, got {bytes(cookie[:COOKIE_SIZE])!r}"
        )
    return bytes(cookie[len(COOKIE_PREFIX) - 3 : len(COOKIE_MAGIC)]).decode("ascii", "replace")


def pack_message(
    sender_id: int,
    type_id: int,
    body: bytes,
    time_s: float | None = None,
    seq: int = 0,
) -> bytes:
    """Return one framed message: header, ``body``, NUL padding to 8 bytes."""
    now = time.time() if time_s is None else time_s
    seconds = math.floor(now)
    micros = min(round((now - seconds) * 1e6), 999_999)
    header = _HEADER.pack(
        HEADER_SIZE + len(body), seconds, micros, sender_id, type_id, seq & 0xFFFFFFFF
    )
    return header + body + b"\0" * (padded(len(body)) - len(body))


def unpack_header(data: bytes | bytearray | memoryview, offset: int = 0) -> Header:
    """Return the header at ``offset`` of ``data`` (which must hold 24 bytes there)."""
    return Header(*_HEADER.unpack_from(data, offset))


def pack_name(name: str) -> bytes:
    """Return a description body: int32 length of name plus NUL, the name, NUL."""
    raw = name.encode()
    if not raw or len(raw) >= MAX_NAME_LENGTH or b"\0" in raw:
        raise ValueError(f"VRPN name must be 1..{MAX_NAME_LENGTH - 1} bytes, no NUL: {name!r}")
    return _NAME_LENGTH.pack(len(raw) + 1) + raw + b"\0"


def unpack_name(body: bytes | memoryview) -> str | None:
    """Return the name in a description body, or None when the body is malformed."""
    if len(body) < _NAME_LENGTH.size:
        return None
    (length,) = _NAME_LENGTH.unpack_from(body)
    if not 2 <= length <= MAX_NAME_LENGTH or _NAME_LENGTH.size + length > len(body):
        return None
    raw = bytes(body[_NAME_LENGTH.size : _NAME_LENGTH.size + length])
    if raw[-1] != 0 or 0 in raw[:-1]:
        return None
    try:
        return raw[:-1].decode()
    except UnicodeDecodeError:
        return None


def pack_description(
    kind: int, described_id: int, name: str, time_s: float | None = None
) -> bytes:
    """Return a sender (``kind`` -1) or type (-2) description of ``described_id``."""
    if kind not in (SENDER_DESCRIPTION, TYPE_DESCRIPTION):
        raise ValueError(f"description kind is -1 (sender) or -2 (type), got {kind}")
    return pack_message(described_id, kind, pack_name(name), time_s)


def pack_pos_quat(
    sensor: int, position: Sequence[float], orientation_xyzw: Sequence[float]
) -> bytes:
    """Return a ``Pos_Quat`` body: sensor, pad, position xyz, quaternion xyzw (64 bytes)."""
    if len(position) != 3 or len(orientation_xyzw) != 4:
        raise ValueError(
            f"Pos_Quat needs 3 position and 4 quaternion values, got "
            f"{len(position)} and {len(orientation_xyzw)}"
        )
    return _POS_QUAT.pack(sensor, 0, *position, *orientation_xyzw)


def unpack_pos_quat(body: bytes | memoryview) -> PosQuat | None:
    """Return the report in a ``Pos_Quat`` body, or None when it is too short."""
    if len(body) < POS_QUAT_SIZE:
        return None
    sensor, _pad, px, py, pz, qx, qy, qz, qw = _POS_QUAT.unpack_from(body)
    return PosQuat(sensor, (px, py, pz), (qx, qy, qz, qw))


@dataclass
class DecoderStats:
    """What a decoder saw: messages framed, and those it could not use."""

    messages: int = 0
    reports: int = 0
    #: Bodies that were malformed (a short Pos_Quat, a bad name) or ids re-described badly.
    rejected: int = 0
    #: Messages of a type or from a sender never described, or of a system type not handled.
    unknown: int = 0


class Decoder:
    """Decodes one connection's byte stream into events, chunk by chunk.

    Holds the connection's id maps (the peer's sender and type ids to names).
    ``expect_cookie`` makes the first 24 bytes the peer's cookie, checked
    before anything else. When the stream breaks, ``feed`` still returns the
    events completed before the break (``failure`` is then set) and raises
    ``VrpnProtocolError`` from then on: the connection must be dropped.
    """

    def __init__(self, expect_cookie: bool = True) -> None:
        self.senders: dict[int, str] = {}
        self.types: dict[int, str] = {}
        self.stats = DecoderStats()
        self.peer_version: str | None = None
        self._buffer = bytearray()
        self._need_cookie = expect_cookie
        self._failed: VrpnProtocolError | None = None
        self._pos_quat_ids: set[int] = set()

    @property
    def failure(self) -> VrpnProtocolError | None:
        """Why the stream broke (then every further ``feed`` raises it), or None."""
        return self._failed

    @property
    def buffered(self) -> int:
        """Bytes received but not yet decoded (part of a message)."""
        return len(self._buffer)

    def feed(self, data: bytes | bytearray | memoryview) -> list[Event]:
        """Take the next chunk of the stream and return the events it completes."""
        if self._failed is not None:
            raise self._failed
        buffer = self._buffer
        buffer += data
        events: list[Event] = []
        offset = fast = 0
        try:
            if self._need_cookie:
                if len(buffer) < COOKIE_SIZE:
                    if not COOKIE_PREFIX.startswith(bytes(buffer[: len(COOKIE_PREFIX)])):
                        check_cookie(bytes(buffer).ljust(COOKIE_SIZE, b"\0"))
                    return events
                self.peer_version = check_cookie(bytes(buffer[:COOKIE_SIZE]))
                self._need_cookie = False
                offset = COOKIE_SIZE
            end = len(buffer)
            senders = self.senders
            pos_quat_ids = self._pos_quat_ids
            unpack_header_from = _HEADER.unpack_from
            unpack_report_from = _POS_QUAT.unpack_from
            append = events.append
            while end - offset >= HEADER_SIZE:
                length, tv_sec, tv_usec, sender_id, type_id, seq = unpack_header_from(
                    buffer, offset
                )
                if length < HEADER_SIZE or length > MAX_MESSAGE_SIZE:
                    raise VrpnProtocolError(
                        f"VRPN message length {length} at stream byte offset "
                        f"{offset} is outside {HEADER_SIZE}..{MAX_MESSAGE_SIZE}: "
                        f"the stream is not VRPN or is corrupt"
                    )
                total = HEADER_SIZE + padded(length - HEADER_SIZE)
                if end - offset < total:
                    break
                start = offset + HEADER_SIZE
                offset += total
                # The hot path: a whole report from a known sender.
                sender = senders.get(sender_id) if type_id in pos_quat_ids else None
                if sender is not None and length >= HEADER_SIZE + POS_QUAT_SIZE:
                    sensor, _pad, px, py, pz, qx, qy, qz, qw = unpack_report_from(buffer, start)
                    fast += 1
                    append(
                        TrackerReport(
                            sender,
                            sensor,
                            (px, py, pz),
                            (qx, qy, qz, qw),
                            tv_sec + tv_usec * 1e-6,
                            seq,
                        )
                    )
                    continue
                header = Header(length, tv_sec, tv_usec, sender_id, type_id, seq)
                event = self._dispatch(header, buffer, start)
                if event is not None:
                    append(event)
        except VrpnProtocolError as error:
            self._failed = error
            if not events:
                raise
            # Deliver what came before the break; the next feed raises.
        finally:
            self.stats.messages += fast
            self.stats.reports += fast
            if offset:
                del buffer[:offset]
        return events

    def _dispatch(self, header: Header, buffer: bytearray, start: int) -> Event | None:
        """Decode the message whose body starts at ``start``; count what cannot be used."""
        stats = self.stats
        body_length = header.length - HEADER_SIZE
        stats.messages += 1
        type_id = header.type_id
        if type_id >= 0:
            type_name = self.types.get(type_id)
            sender = self.senders.get(header.sender_id)
            if type_name is None or sender is None:
                stats.unknown += 1
                return None
            if type_name == POS_QUAT_TYPE:
                if body_length < POS_QUAT_SIZE:
                    stats.rejected += 1
                    return None
                sensor, _pad, px, py, pz, qx, qy, qz, qw = _POS_QUAT.unpack_from(buffer, start)
                stats.reports += 1
                return TrackerReport(
                    sender,
                    sensor,
                    (px, py, pz),
                    (qx, qy, qz, qw),
                    header.tv_sec + header.tv_usec * 1e-6,
                    header.seq,
                )
            return Message(sender, type_name, header, bytes(buffer[start : start + body_length]))
        if type_id in (SENDER_DESCRIPTION, TYPE_DESCRIPTION):
            name = unpack_name(bytes(buffer[start : start + body_length]))
            if name is None or header.sender_id < 0:
                stats.rejected += 1
                return None
            if type_id == SENDER_DESCRIPTION:
                self.senders[header.sender_id] = name
                return Described("sender", header.sender_id, name)
            self.types[header.sender_id] = name
            if name == POS_QUAT_TYPE:
                self._pos_quat_ids.add(header.sender_id)
            else:
                self._pos_quat_ids.discard(header.sender_id)
            return Described("type", header.sender_id, name)
        if type_id == DISCONNECT_MESSAGE:
            return Disconnect(header)
        stats.unknown += 1
        return None
