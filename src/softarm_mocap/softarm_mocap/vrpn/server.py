"""A VRPN tracker server: serves ``Pos_Quat`` reports to every connected client over TCP.

It stands in for XINGYING's VRPN output in tests, the benchmark and the fake
hardware, and behaves as a VRPN 07.35 server does on a TCP-only connection: it
sends its cookie as soon as a client connects, checks the client's cookie,
describes its senders and types before the first message that uses them, and
answers ``vrpn_Base ping_message`` with ``pong``, so a real VRPN client (such as
``vrpn_print_devices Tip@localhost``) accepts it too.

One background thread accepts connections and reads what clients send;
``publish`` and ``publish_frame`` may be called from any thread.
"""

from __future__ import annotations

import contextlib
import logging
import selectors
import socket
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

from softarm_mocap.vrpn.codec import (
    DEFAULT_PORT,
    PING_TYPE,
    PONG_TYPE,
    POS_QUAT_TYPE,
    SENDER_DESCRIPTION,
    TYPE_DESCRIPTION,
    Decoder,
    Disconnect,
    Message,
    VrpnProtocolError,
    pack_cookie,
    pack_description,
    pack_message,
    pack_pos_quat,
    sender_name,
)
from softarm_mocap.vrpn.worker import Worker

_log = logging.getLogger(__name__)

#: How long a client may take to send its cookie before it is dropped.
_HANDSHAKE_TIMEOUT_S = 5.0
_POLL_S = 0.1


class FrameReport(NamedTuple):
    """One body's pose in a frame ``VrpnServer.publish_frame`` sends."""

    tracker_name: str
    position: Sequence[float]
    orientation_xyzw: Sequence[float]
    sensor: int = 0


@dataclass(eq=False)
class _Client:
    """One connected client: its socket, its stream decoder, what it has been told."""

    sock: socket.socket
    address: tuple[str, int]
    accepted: float
    decoder: Decoder = field(default_factory=Decoder)
    ready: bool = False
    described_senders: set[int] = field(default_factory=set)


class VrpnServer:
    """Serve tracker poses over VRPN on ``host:port`` (port 0 picks a free port)."""

    def __init__(
        self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, send_timeout_s: float = 1.0
    ) -> None:
        self.host = host
        self._requested_port = port
        self._send_timeout_s = send_timeout_s
        self._listener: socket.socket | None = None
        self._worker = Worker("vrpn-server")
        self._stop = self._worker.stopping
        self._lock = threading.Lock()
        self._clients: list[_Client] = []
        self._changed = threading.Condition(self._lock)
        self._sender_ids: dict[str, int] = {}
        self._type_ids: dict[str, int] = {POS_QUAT_TYPE: 0, PONG_TYPE: 1}
        self._seq = 0
        #: Messages sent, per client connection, since start.
        self.sent = 0

    @property
    def port(self) -> int:
        """The port the server listens on (the real one when 0 was asked for)."""
        if self._listener is None:
            return self._requested_port
        return self._listener.getsockname()[1]

    @property
    def client_count(self) -> int:
        """Clients that completed the cookie exchange."""
        with self._lock:
            return sum(1 for c in self._clients if c.ready)

    def start(self) -> VrpnServer:
        """Bind, listen and serve on a background thread; return self."""
        if self._listener is not None:
            raise RuntimeError("VrpnServer already started")
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((self.host, self._requested_port))
        except OSError as error:
            listener.close()
            raise OSError(
                error.errno, f"VRPN server cannot bind {self.host}:{self._requested_port}: {error}"
            ) from None
        listener.listen(8)
        listener.setblocking(False)
        self._listener = listener
        self._worker.start(self._serve)
        return self

    def stop(self) -> None:
        """Close every connection and the listening socket; wait for the thread."""
        self._worker.stop()
        with self._lock:
            for client in self._clients:
                client.sock.close()
            self._clients.clear()
            self._changed.notify_all()
        if self._listener is not None:
            self._listener.close()
            self._listener = None

    def __enter__(self) -> VrpnServer:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    def wait_for_clients(self, count: int = 1, timeout: float = 10.0) -> bool:
        """Wait until ``count`` clients completed the handshake; False on timeout."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while sum(1 for c in self._clients if c.ready) < count:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(left)
        return True

    def publish(
        self,
        tracker_name: str,
        position: Sequence[float],
        orientation_xyzw: Sequence[float],
        sensor: int = 0,
        time_s: float | None = None,
    ) -> int:
        """Send one ``Pos_Quat`` report to every connected client; return how many got it.

        ``tracker_name`` may be ``Name`` or ``Name@host`` (the sender is ``Name``);
        ``time_s`` is the header's wall-clock time (now when None).
        """
        return self.publish_frame(
            [FrameReport(tracker_name, position, orientation_xyzw, sensor)], time_s
        )

    def publish_frame(self, reports: Sequence[FrameReport], time_s: float | None = None) -> int:
        """Send one capture frame's reports to every client in one write; return how many got it.

        A VRPN server's trackers pack their reports into the connection's buffer, and
        its main loop sends the buffer once per frame: a client reads a frame's bodies
        in one wake, not one per body.
        """
        bodies = [
            (
                sender_name(r.tracker_name),
                pack_pos_quat(
                    r.sensor,
                    [float(v) for v in r.position],
                    [float(v) for v in r.orientation_xyzw],
                ),
            )
            for r in reports
        ]
        with self._lock:
            messages = []
            for name, body in bodies:
                sender_id = self._sender_ids.setdefault(name, len(self._sender_ids))
                self._seq += 1
                message = pack_message(
                    sender_id, self._type_ids[POS_QUAT_TYPE], body, time_s, self._seq
                )
                messages.append((sender_id, name, message))
            return self._send_all(messages)

    def _send_all(self, messages: list[tuple[int, str, bytes]]) -> int:
        """Send ``(sender id, name, message)``s to every ready client at once (lock held)."""
        delivered = 0
        for client in list(self._clients):
            if not client.ready:
                continue
            described = set(client.described_senders)
            data = bytearray()
            for sender_id, name, message in messages:
                if sender_id not in described:
                    data += pack_description(SENDER_DESCRIPTION, sender_id, name)
                    described.add(sender_id)
                data += message
            if self._send(client, bytes(data)):
                client.described_senders = described
                delivered += 1
        return delivered

    def _send(self, client: _Client, data: bytes) -> bool:
        """Send to one client (lock held); drop the client when it cannot take it."""
        try:
            client.sock.sendall(data)
        except OSError as error:
            _log.info("VRPN client %s:%d dropped: %s", *client.address, error)
            self._drop(client)
            return False
        self.sent += 1
        return True

    def _drop(self, client: _Client) -> None:
        """Forget one client and shut its socket down (lock held).

        Any thread may drop a client; only the server thread closes the socket
        (in ``_forget``), because only it may touch the selector.
        """
        if client in self._clients:
            self._clients.remove(client)
            self._changed.notify_all()
        with contextlib.suppress(OSError):
            client.sock.shutdown(socket.SHUT_RDWR)

    def _forget(self, selector: selectors.BaseSelector, client: _Client) -> None:
        """Drop a client and close its socket (server thread, lock held)."""
        self._drop(client)
        with contextlib.suppress(KeyError, ValueError):
            selector.unregister(client.sock)
        client.sock.close()

    def _serve(self) -> None:
        """Accept clients, read their cookies and pings, until stopped."""
        assert self._listener is not None
        selector = selectors.DefaultSelector()
        selector.register(self._listener, selectors.EVENT_READ, None)
        try:
            while not self._stop.is_set():
                for key, _mask in selector.select(_POLL_S):
                    if key.data is None:
                        self._accept(selector)
                    else:
                        self._receive(selector, key.data)
                self._expire_handshakes(selector)
        finally:
            selector.close()

    def _accept(self, selector: selectors.BaseSelector) -> None:
        """Take one new connection and send it our cookie."""
        try:
            sock, address = self._listener.accept()  # type: ignore[union-attr]
        except (BlockingIOError, OSError):
            return
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(self._send_timeout_s)
        client = _Client(sock, address[:2], time.monotonic())
        with self._lock:
            self._clients.append(client)
            selector.register(sock, selectors.EVENT_READ, client)
            if not self._send(client, pack_cookie()):
                self._forget(selector, client)

    def _receive(self, selector: selectors.BaseSelector, client: _Client) -> None:
        """Read what a client sent: its cookie, then descriptions, pings, disconnect."""
        try:
            data = client.sock.recv(65536)
        except (BlockingIOError, TimeoutError):
            return
        except OSError:
            data = b""
        try:
            if not data:
                raise ConnectionResetError("closed by client")
            events = client.decoder.feed(data)
        except (ConnectionResetError, VrpnProtocolError) as error:
            _log.info("VRPN client %s:%d gone: %s", *client.address, error)
            with self._lock:
                self._forget(selector, client)
            return
        with self._lock:
            if not client.ready and client.decoder.peer_version is not None:
                self._greet(client)
            for event in events:
                if isinstance(event, Disconnect):
                    self._forget(selector, client)
                    return
                if isinstance(event, Message) and event.type == PING_TYPE:
                    self._pong(client, event.sender)
            if client.decoder.failure is not None:
                _log.info("VRPN client %s:%d gone: %s", *client.address, client.decoder.failure)
                self._forget(selector, client)

    def _greet(self, client: _Client) -> None:
        """The client's cookie checked out: describe every sender and type (lock held)."""
        descriptions = b"".join(
            [pack_description(TYPE_DESCRIPTION, i, n) for n, i in self._type_ids.items()]
            + [pack_description(SENDER_DESCRIPTION, i, n) for n, i in self._sender_ids.items()]
        )
        if self._send(client, descriptions):
            client.ready = True
            client.described_senders.update(self._sender_ids.values())
            self._changed.notify_all()

    def _pong(self, client: _Client, name: str) -> None:
        """Answer a ping from the client's ``name`` with a pong from our ``name`` (lock held)."""
        sender_id = self._sender_ids.setdefault(name, len(self._sender_ids))
        data = pack_message(sender_id, self._type_ids[PONG_TYPE], b"")
        if sender_id not in client.described_senders:
            data = pack_description(SENDER_DESCRIPTION, sender_id, name) + data
        if self._send(client, data):
            client.described_senders.add(sender_id)

    def _expire_handshakes(self, selector: selectors.BaseSelector) -> None:
        """Drop clients that never sent a VRPN cookie."""
        now = time.monotonic()
        with self._lock:
            for client in list(self._clients):
                if not client.ready and now - client.accepted > _HANDSHAKE_TIMEOUT_S:
                    _log.info("VRPN client %s:%d sent no cookie", *client.address)
                    self._forget(selector, client)
