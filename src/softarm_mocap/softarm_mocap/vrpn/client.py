"""A VRPN tracker client: connects, exchanges cookies, delivers ``Pos_Quat`` reports.

The client runs its socket on a background thread and never gives up: when the
server goes away (or was never there, or turns out not to speak VRPN, or goes
silent with the socket open, as a hung mocap computer or a pulled cable does) it
closes the connection, waits with exponential backoff and connects again. The
backoff starts over only after a connection delivered a report, so a peer that
accepts and then talks nonsense is retried ever more slowly. A silent connection
is first pinged (VRPN's ping, which every tracker answers with a pong) and dropped
only when even that gets no answer within ``read_timeout_s``. Every
report of every tracker the server sends is delivered, with its arrival time,
to a callback or through an iterator; messages of other types and from other
senders are decoded, counted and ignored. The connection state and the reason
of the last failure are observable, so a node can say what is wrong.
"""

from __future__ import annotations

import contextlib
import enum
import queue
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

from softarm_mocap.vrpn.codec import (
    DEFAULT_PORT,
    PING_TYPE,
    SENDER_DESCRIPTION,
    TYPE_DESCRIPTION,
    Decoder,
    DecoderStats,
    Disconnect,
    TrackerReport,
    VrpnProtocolError,
    pack_cookie,
    pack_description,
    pack_message,
)
from softarm_mocap.vrpn.worker import Worker

ReportCallback = Callable[[TrackerReport, int], None]
StateCallback = Callable[["ConnectionState", str], None]

_RECV_BYTES = 65536
_POLL_S = 0.1


class ConnectionState(enum.Enum):
    """Where the client is: not running, trying, talking to a VRPN server, or waiting to retry."""

    STOPPED = "stopped"
    CONNECTING = "connecting"
    CONNECTED = "connected"
    DISCONNECTED = "disconnected"


@dataclass
class ClientStats:
    """Counters over the client's whole life (all connections)."""

    connects: int = 0
    disconnects: int = 0
    protocol_errors: int = 0
    messages: int = 0
    reports: int = 0
    rejected: int = 0
    unknown: int = 0
    #: Reports thrown away because the iterator's queue was full.
    overflowed: int = 0
    #: Reports of senders beyond ``max_senders`` distinct names, not delivered.
    ignored_senders: int = 0
    #: Connections dropped because the server said nothing for ``read_timeout_s``.
    silent_drops: int = 0


class VrpnClient:
    """Receive tracker reports from a VRPN server at ``host:port``.

    ``on_report(report, arrival_ns)`` is called on the client's thread for each
    report, ``arrival_ns`` read from ``clock`` (nanoseconds) right after the read
    that completed it; without a callback, iterate ``reports()``.
    ``on_state(state, detail)`` is called on every state change.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        on_report: ReportCallback | None = None,
        on_state: StateCallback | None = None,
        clock: Callable[[], int] = time.time_ns,
        connect_timeout_s: float = 2.0,
        backoff_min_s: float = 0.1,
        backoff_max_s: float = 5.0,
        read_timeout_s: float = 3.0,
        max_senders: int = 64,
        queue_size: int = 10_000,
    ) -> None:
        if not 0 < backoff_min_s <= backoff_max_s:
            raise ValueError(
                f"need 0 < backoff_min_s <= backoff_max_s, got {backoff_min_s}, {backoff_max_s}"
            )
        if not read_timeout_s > 3 * _POLL_S:
            raise ValueError(f"read_timeout_s must exceed {3 * _POLL_S} s, got {read_timeout_s}")
        if max_senders < 1:
            raise ValueError(f"max_senders must be at least 1, got {max_senders}")
        self.host = host
        self.port = port
        self._on_report = on_report
        self._on_state = on_state
        self._clock = clock
        self._connect_timeout_s = connect_timeout_s
        self._backoff_min_s = backoff_min_s
        self._backoff_max_s = backoff_max_s
        self._read_timeout_s = read_timeout_s
        self._max_senders = max_senders
        #: Reports delivered on the current connection (the backoff resets only after one).
        self._session_reports = 0
        self._queue: queue.Queue[tuple[TrackerReport, int]] = queue.Queue(queue_size)
        self._worker = Worker("vrpn-client")
        self._stop = self._worker.stopping
        self._lock = threading.Lock()
        self._stats = ClientStats()
        self._decoder: Decoder | None = None
        self._senders_seen: dict[str, int] = {}
        self.state = ConnectionState.STOPPED
        #: Why the last connection ended or failed ("" when none did).
        self.last_error = ""
        #: ``time.monotonic()`` of the last state change.
        self.state_since = time.monotonic()

    @property
    def stats(self) -> ClientStats:
        """A snapshot of the counters, including the current connection's."""
        with self._lock:
            snapshot = replace(self._stats)
            if self._decoder is not None:
                _add(snapshot, self._decoder.stats)
        return snapshot

    @property
    def senders_seen(self) -> dict[str, int]:
        """Reports received per sender name, over all connections."""
        with self._lock:
            return dict(self._senders_seen)

    @property
    def running(self) -> bool:
        """True while the client's thread runs (it survives every connection failure)."""
        return self._worker.alive

    def start(self) -> VrpnClient:
        """Connect (and keep reconnecting) on a background thread; return self."""
        self._worker.start(self._run)
        return self

    def stop(self) -> None:
        """Close the connection and stop the thread."""
        self._worker.stop()
        self._set_state(ConnectionState.STOPPED, "stopped")

    def __enter__(self) -> VrpnClient:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    def reports(self, timeout: float | None = None) -> Iterator[tuple[TrackerReport, int]]:
        """Yield ``(report, arrival_ns)`` as they arrive; end after ``timeout`` s of silence."""
        if self._on_report is not None:
            raise RuntimeError("reports() is for a client without an on_report callback")
        while not self._stop.is_set():
            try:
                yield self._queue.get(timeout=timeout if timeout is not None else _POLL_S)
            except queue.Empty:
                if timeout is not None:
                    return

    def _set_state(self, state: ConnectionState, detail: str) -> None:
        if state is self.state:
            return
        self.state = state
        self.state_since = time.monotonic()
        if self._on_state is not None:
            self._on_state(state, detail)

    def _run(self) -> None:
        """Connect, receive until the connection ends, back off, repeat until stopped."""
        backoff = self._backoff_min_s
        while not self._stop.is_set():
            target = f"{self.host}:{self.port}"
            self._set_state(ConnectionState.CONNECTING, f"connecting to {target}")
            try:
                self._session()
                detail = f"connection to {target} closed"
            except VrpnProtocolError as error:
                with self._lock:
                    self._stats.protocol_errors += 1
                detail = f"{target} does not speak VRPN: {error}"
            except OSError as error:
                detail = f"no VRPN connection to {target}: {error.strerror or error}"
            if self._stop.is_set():
                break
            if self.state is ConnectionState.CONNECTED:
                if self._session_reports:
                    backoff = self._backoff_min_s
                with self._lock:
                    self._stats.disconnects += 1
            self.last_error = detail
            self._set_state(ConnectionState.DISCONNECTED, f"{detail}; retrying in {backoff:.1f} s")
            self._stop.wait(backoff)
            backoff = min(backoff * 2, self._backoff_max_s)

    def _session(self) -> None:
        """One connection: cookie exchange, then reports until it ends or we stop."""
        sock = socket.create_connection((self.host, self.port), timeout=self._connect_timeout_s)
        decoder = Decoder()
        self._session_reports = 0
        with self._lock:
            self._decoder = decoder
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.sendall(pack_cookie())
            sock.settimeout(_POLL_S)
            deadline = time.monotonic() + self._connect_timeout_s
            heard = time.monotonic()
            #: Our sender ids on this connection, by name (the ping's type has id 0).
            described: dict[str, int] = {}
            pinged = False
            while not self._stop.is_set():
                try:
                    data = sock.recv(_RECV_BYTES)
                except TimeoutError:
                    if decoder.peer_version is None and time.monotonic() > deadline:
                        raise VrpnProtocolError(
                            f"no VRPN cookie within {self._connect_timeout_s} s of connecting"
                        ) from None
                    silent_s = time.monotonic() - heard
                    self._check_silence(silent_s)
                    if not pinged and silent_s > self._read_timeout_s / 3:
                        pinged = self._ping(sock, described)
                    continue
                if not data:
                    raise ConnectionResetError(0, "closed by the server")
                heard, pinged = time.monotonic(), False
                arrival_ns = self._clock()
                try:
                    events = decoder.feed(data)
                finally:
                    if decoder.peer_version is not None:
                        self._connected(decoder.peer_version)
                for event in events:
                    if isinstance(event, TrackerReport):
                        self._deliver(event, arrival_ns)
                    elif isinstance(event, Disconnect):
                        raise ConnectionResetError(0, "the server sent a disconnect message")
                if decoder.failure is not None:
                    raise decoder.failure
        finally:
            sock.close()
            with self._lock:
                _add(self._stats, decoder.stats)
                self._decoder = None

    def _check_silence(self, silent_s: float) -> None:
        """Drop a connection whose server said nothing, not even a pong, for too long."""
        if silent_s > self._read_timeout_s:
            with self._lock:
                self._stats.silent_drops += 1
            raise TimeoutError(
                f"the server sent nothing for {silent_s:.1f} s (read_timeout_s "
                f"{self._read_timeout_s:g}): a hung server or a broken link"
            )

    def _ping(self, sock: socket.socket, described: dict[str, int]) -> bool:
        """Ask the last tracker heard from for a pong; False when none was heard yet."""
        with self._lock:
            sender = next(reversed(self._senders_seen), None)
        if sender is None:
            return False
        data = b""
        if not described:
            data += pack_description(TYPE_DESCRIPTION, 0, PING_TYPE)
        if sender not in described:
            described[sender] = len(described)
            data += pack_description(SENDER_DESCRIPTION, described[sender], sender)
        sock.sendall(data + pack_message(described[sender], 0, b""))
        return True

    def _connected(self, version: str) -> None:
        """The server's cookie checked out (counted once per connection)."""
        if self.state is not ConnectionState.CONNECTED:
            with self._lock:
                self._stats.connects += 1
            self._set_state(
                ConnectionState.CONNECTED,
                f"connected to VRPN {version} server {self.host}:{self.port}",
            )

    def _deliver(self, report: TrackerReport, arrival_ns: int) -> None:
        with self._lock:
            known = report.sender in self._senders_seen
            if not known and len(self._senders_seen) >= self._max_senders:
                # A server streaming thousands of names must not grow us without bound.
                self._stats.ignored_senders += 1
                return
            self._senders_seen[report.sender] = self._senders_seen.get(report.sender, 0) + 1
        self._session_reports += 1
        if self._on_report is not None:
            self._on_report(report, arrival_ns)
            return
        while True:
            try:
                self._queue.put_nowait((report, arrival_ns))
                return
            except queue.Full:
                with contextlib.suppress(queue.Empty):
                    self._queue.get_nowait()
                with self._lock:
                    self._stats.overflowed += 1


def _add(total: ClientStats, decoder: DecoderStats) -> None:
    """Add one connection's decoder counters to ``total``."""
    total.messages += decoder.messages
    total.reports += decoder.reports
    total.rejected += decoder.rejected
    total.unknown += decoder.unknown
