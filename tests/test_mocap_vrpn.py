"""VRPN without ROS: the codec, the streaming decoder, the server and the client over loopback."""

from __future__ import annotations

import socket
import struct
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harness import wait_until
from softarm_mocap.vrpn import (
    ConnectionState,
    FrameReport,
    VrpnClient,
    VrpnProtocolError,
    VrpnServer,
    codec,
)
from softarm_mocap.vrpn.codec import (
    POS_QUAT_TYPE,
    SENDER_DESCRIPTION,
    TYPE_DESCRIPTION,
    Decoder,
    Described,
    Message,
    TrackerReport,
)

# ---------------------------------------------------------------- codec


def test_cookie_is_the_vrpn_0735_cookie_and_checks() -> None:
    cookie = codec.pack_cookie()
    assert cookie == b"vrpn: ver. 07.35  0" + b"\0" * 5
    assert len(cookie) == 24
    assert codec.check_cookie(cookie) == "07.35"
    assert codec.check_cookie(b"vrpn: ver. 07.20  0".ljust(24, b"\0")) == "07.20"
    with pytest.raises(VrpnProtocolError, match="not a VRPN"):
        codec.check_cookie(b"HTTP/1.1 400 Bad Request\r\n")
    with pytest.raises(VrpnProtocolError, match="24 bytes"):
        codec.check_cookie(b"vrpn: ver. 07")


def test_message_header_layout_and_padding() -> None:
    body = b"abcde"
    data = codec.pack_message(7, 3, body, time_s=1234.5678905, seq=99)
    assert len(data) == 24 + 8  # body padded to 8
    length, sec, usec, sender, type_id, seq = struct.unpack(">iiiiiI", data[:24])
    assert (length, sec, usec, sender, type_id, seq) == (29, 1234, 567890, 7, 3, 99)
    assert data[24:29] == body and data[29:] == b"\0\0\0"
    header = codec.unpack_header(data)
    assert header.length == 29 and header.time_s == pytest.approx(1234.56789)


def test_description_and_pos_quat_round_trip() -> None:
    data = codec.pack_description(SENDER_DESCRIPTION, 4, "Tip")
    header = codec.unpack_header(data)
    assert (header.sender_id, header.type_id) == (4, -1)
    body = data[24 : header.length]
    assert body == struct.pack(">i", 4) + b"Tip\0"
    assert codec.unpack_name(body) == "Tip"
    assert codec.unpack_name(struct.pack(">i", 9) + b"Tip\0") is None  # length past the body
    assert codec.unpack_name(struct.pack(">i", 3) + b"Tip") is None  # no NUL

    pq = codec.pack_pos_quat(2, (0.1, -2.0, 3e3), (0.0, 0.0, 0.6, 0.8))
    assert len(pq) == 64 == codec.POS_QUAT_SIZE
    assert struct.unpack(">ii7d", pq) == (2, 0, 0.1, -2.0, 3e3, 0.0, 0.0, 0.6, 0.8)
    assert codec.unpack_pos_quat(pq) == (2, (0.1, -2.0, 3e3), (0.0, 0.0, 0.6, 0.8))
    assert codec.unpack_pos_quat(pq[:63]) is None
    assert codec.sender_name("Tip@192.168.1.10") == "Tip" == codec.sender_name("Tip")


def _stream(reports: list[tuple[str, int, tuple, tuple]], cookie: bool = True) -> bytes:
    """A server-side byte stream: cookie, descriptions, reports, a ping in between."""
    senders: dict[str, int] = {}
    parts = [codec.pack_cookie()] if cookie else []
    parts.append(codec.pack_description(TYPE_DESCRIPTION, 5, POS_QUAT_TYPE))
    parts.append(codec.pack_description(TYPE_DESCRIPTION, 2, codec.PING_TYPE))
    for seq, (name, sensor, position, quat) in enumerate(reports):
        if name not in senders:
            senders[name] = 10 + len(senders)
            parts.append(codec.pack_description(SENDER_DESCRIPTION, senders[name], name))
        parts.append(
            codec.pack_message(
                senders[name], 5, codec.pack_pos_quat(sensor, position, quat), 100.0 + seq, seq
            )
        )
        if seq % 3 == 0:
            parts.append(codec.pack_message(senders[name], 2, b"", 100.0, 0))
    return b"".join(parts)


REPORTS = [
    ("Base", 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
    ("Tip", 0, (0.1, 0.2, 0.3), (0.0, 0.0, 0.6, 0.8)),
    ("Tip", 1, (1.0, 2.0, 3.0), (0.5, 0.5, 0.5, 0.5)),
    ("Base", 0, (-1.0, 0.0, 999999.9999), (0.0, 0.0, 0.0, 0.0)),
]


def _reports(events: list) -> list[TrackerReport]:
    return [e for e in events if isinstance(e, TrackerReport)]


def test_decoder_decodes_a_whole_stream_with_names_and_times() -> None:
    decoder = Decoder()
    events = decoder.feed(_stream(REPORTS))
    reports = _reports(events)
    assert [(r.sender, r.sensor, r.position, r.orientation_xyzw) for r in reports] == REPORTS
    assert [r.server_time_s for r in reports] == [100.0, 101.0, 102.0, 103.0]
    assert [r.seq for r in reports] == [0, 1, 2, 3]
    assert decoder.peer_version == "07.35"
    assert decoder.senders == {10: "Base", 11: "Tip"}
    assert Described("type", 5, POS_QUAT_TYPE) in events
    pings = [e for e in events if isinstance(e, Message)]
    assert len(pings) == 2 and pings[0].type == codec.PING_TYPE
    assert decoder.stats.rejected == 0 and decoder.stats.unknown == 0
    assert decoder.buffered == 0


def test_single_byte_chunks_decode_the_same_as_whole() -> None:
    data = _stream(REPORTS * 5)
    whole = Decoder().feed(data)
    decoder = Decoder()
    pieces = [event for i in range(len(data)) for event in decoder.feed(data[i : i + 1])]
    assert pieces == whole
    assert len(_reports(pieces)) == 20


def test_unknown_types_and_senders_are_counted_and_skipped() -> None:
    data = b"".join(
        [
            codec.pack_cookie(),
            codec.pack_description(TYPE_DESCRIPTION, 0, POS_QUAT_TYPE),
            # A report from sender 3 before it was described: unusable.
            codec.pack_message(3, 0, codec.pack_pos_quat(0, (1, 2, 3), (0, 0, 0, 1))),
            # A message of type 9, never described.
            codec.pack_message(3, 9, b"12345678"),
            # A UDP description and a log description (system types a client does not use).
            codec.pack_message(0, -3, b"127.0.0.1\0"),
            codec.pack_message(0, -4, b""),
            codec.pack_description(SENDER_DESCRIPTION, 3, "Tip"),
            # A Pos_Quat too short to hold a report.
            codec.pack_message(3, 0, b"\0" * 40),
            codec.pack_message(3, 0, codec.pack_pos_quat(0, (1, 2, 3), (0, 0, 0, 1))),
        ]
    )
    decoder = Decoder()
    reports = _reports(decoder.feed(data))
    assert [r.position for r in reports] == [(1.0, 2.0, 3.0)]
    assert decoder.stats.unknown == 4
    assert decoder.stats.rejected == 1
    assert decoder.stats.messages == 8


def test_a_non_vrpn_peer_is_a_clear_protocol_error() -> None:
    decoder = Decoder()
    with pytest.raises(VrpnProtocolError, match="not a VRPN"):
        decoder.feed(b"SSH-2.0-OpenSSH_9.6\r\n")
    with pytest.raises(VrpnProtocolError):  # stays failed
        decoder.feed(codec.pack_cookie())
    # Garbage after a good cookie: a length no VRPN message can have.
    decoder = Decoder()
    with pytest.raises(VrpnProtocolError, match="length"):
        decoder.feed(codec.pack_cookie() + struct.pack(">iiiiiI", 7, 0, 0, 0, 0, 0))
    # What came before the break in the same chunk is still delivered, then it raises.
    decoder = Decoder()
    stream = _stream(REPORTS[:2]) + struct.pack(">iiiiiI", 2**30, 0, 0, 0, 0, 0)
    assert len(_reports(decoder.feed(stream))) == 2
    assert decoder.failure is not None
    with pytest.raises(VrpnProtocolError, match="length"):
        decoder.feed(b"")


@st.composite
def corrupted_streams(draw: st.DrawFn) -> tuple[bytes, int, int]:
    """A valid stream with some messages' bodies damaged; returns it, reports and rejects."""
    n = draw(st.integers(1, 12))
    parts = [codec.pack_cookie(), codec.pack_description(TYPE_DESCRIPTION, 0, POS_QUAT_TYPE)]
    parts.append(codec.pack_description(SENDER_DESCRIPTION, 1, "Tip"))
    good = rejected = 0
    for _ in range(n):
        kind = draw(st.sampled_from(["report", "short", "bad_name", "junk_type"]))
        if kind == "report":
            values = draw(st.lists(st.floats(allow_nan=True), min_size=7, max_size=7))
            parts.append(codec.pack_message(1, 0, codec.pack_pos_quat(0, values[:3], values[3:])))
            good += 1
        elif kind == "short":
            parts.append(codec.pack_message(1, 0, draw(st.binary(max_size=63))))
            rejected += 1
        elif kind == "bad_name":
            junk = draw(st.binary(max_size=40))
            body = struct.pack(">i", draw(st.integers(-5, 200))) + junk
            if codec.unpack_name(body) is None:
                parts.append(codec.pack_message(2, SENDER_DESCRIPTION, body))
                rejected += 1
        else:
            parts.append(codec.pack_message(1, 77, draw(st.binary(max_size=100))))
    return b"".join(parts), good, rejected


@settings(max_examples=150, deadline=None)
@given(corrupted_streams(), st.lists(st.integers(1, 97), min_size=1, max_size=20))
def test_fuzz_damaged_bodies_are_counted_and_the_stream_survives(
    stream: tuple[bytes, int, int], cuts: list[int]
) -> None:
    data, good, rejected = stream
    decoder = Decoder()
    events: list = []
    offset, i = 0, 0
    while offset < len(data):
        size = cuts[i % len(cuts)]
        events += decoder.feed(data[offset : offset + size])
        offset += size
        i += 1
    assert len(_reports(events)) == good
    assert decoder.stats.rejected == rejected
    assert decoder.buffered == 0


@settings(max_examples=300, deadline=None)
@given(
    st.binary(max_size=400),
    st.integers(0, 600),
    st.lists(st.integers(1, 64), min_size=1, max_size=8),
)
def test_fuzz_garbage_and_truncation_never_crash_the_decoder(
    garbage: bytes, cut: int, chunks: list[int]
) -> None:
    # A valid start, truncated anywhere, then garbage: only VrpnProtocolError may escape.
    data = (_stream(REPORTS)[:cut] + garbage) if cut else garbage
    for cookie in (True, False):
        decoder = Decoder(expect_cookie=cookie)
        offset, i = 0, 0
        try:
            while offset < len(data):
                for event in decoder.feed(data[offset : offset + chunks[i % len(chunks)]]):
                    assert isinstance(event, (TrackerReport, Described, Message, codec.Disconnect))
                offset += chunks[i % len(chunks)]
                i += 1
        except VrpnProtocolError:
            with pytest.raises(VrpnProtocolError):
                decoder.feed(b"")
        stats = decoder.stats
        assert stats.reports + stats.rejected + stats.unknown <= stats.messages


# ---------------------------------------------------------------- server and client


@pytest.fixture
def server() -> VrpnServer:
    with VrpnServer(port=0) as running:
        yield running


def _raw_connect(port: int) -> tuple[socket.socket, Decoder, list]:
    sock = socket.create_connection(("127.0.0.1", port), timeout=5)
    sock.sendall(codec.pack_cookie())
    return sock, Decoder(), []


def _read_until(sock: socket.socket, decoder: Decoder, events: list, condition) -> list:
    deadline = time.monotonic() + 5
    while not condition(events):
        assert time.monotonic() < deadline, events
        events += decoder.feed(sock.recv(4096))
    return events


def test_server_speaks_vrpn_to_a_raw_socket(server: VrpnServer) -> None:
    assert server.port != 0
    sock, decoder, events = _raw_connect(server.port)
    with sock:
        assert server.wait_for_clients(1, timeout=5)
        assert server.publish("Tip@somehost", (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), sensor=0) == 1
        _read_until(sock, decoder, events, _reports)
        assert decoder.peer_version == "07.35"
        report = _reports(events)[0]
        assert report.sender == "Tip" and report.position == (1.0, 2.0, 3.0)
        assert abs(report.server_time_s - time.time()) < 5
        # The type was described before the sender, the sender before its first report.
        kinds = [(e.kind, e.name) for e in events if isinstance(e, Described)]
        assert ("type", POS_QUAT_TYPE) in kinds and ("sender", "Tip") in kinds
        # A ping from the client is answered with a pong from the same sender.
        sock.sendall(
            codec.pack_description(TYPE_DESCRIPTION, 0, codec.PING_TYPE)
            + codec.pack_description(SENDER_DESCRIPTION, 0, "Tip")
            + codec.pack_message(0, 0, b"")
        )
        _read_until(
            sock,
            decoder,
            events,
            lambda e: any(isinstance(m, Message) and m.type == codec.PONG_TYPE for m in e),
        )


def test_a_frame_reaches_a_client_in_one_write_with_every_body(
    server: VrpnServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    # A VRPN server sends what its trackers packed once per main loop: one wake a frame.
    writes: list[bytes] = []
    send = server._send
    monkeypatch.setattr(
        server, "_send", lambda client, data: writes.append(data) or send(client, data)
    )
    sock, decoder, events = _raw_connect(server.port)
    with sock:
        assert server.wait_for_clients(1, timeout=5)
        writes.clear()
        frame = [
            FrameReport("base", (0.0, 0.0, 1.0), (0.0, 0.0, 0.0, 1.0)),
            FrameReport("tip@xingying", (0.1, 0.2, 0.3), (0.0, 0.0, 1.0, 0.0), sensor=2),
            FrameReport("cup", (0.5, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
        ]
        assert server.publish_frame(frame, time_s=1234.5) == 1
        assert server.publish_frame(frame[:2], time_s=1235.0) == 1
        assert len(writes) == 2
        _read_until(sock, decoder, events, lambda e: len(_reports(e)) == 5)
    reports = _reports(events)
    assert [(r.sender, r.sensor, r.position) for r in reports[:3]] == [
        ("base", 0, (0.0, 0.0, 1.0)),
        ("tip", 2, (0.1, 0.2, 0.3)),
        ("cup", 0, (0.5, 0.0, 0.0)),
    ]
    assert [r.server_time_s for r in reports] == [1234.5] * 3 + [1235.0] * 2
    assert [r.seq for r in reports] == sorted({r.seq for r in reports})
    # Each sender described once, before its first report; the second frame needs none.
    senders = [e.name for e in events if isinstance(e, Described) and e.kind == "sender"]
    assert senders == ["base", "tip", "cup"]


def test_server_drops_a_client_with_a_wrong_cookie(server: VrpnServer) -> None:
    with socket.create_connection(("127.0.0.1", server.port), timeout=5) as sock:
        sock.sendall(b"GET / HTTP/1.0\r\n\r\n".ljust(24, b" "))
        received = b""
        while chunk := sock.recv(4096):
            received += chunk
        assert received.startswith(b"vrpn: ver. 07.35")
    assert server.client_count == 0


def test_client_receives_many_trackers_and_ignores_unknown_senders(server: VrpnServer) -> None:
    received: list[tuple[TrackerReport, int]] = []
    got = threading.Event()

    def on_report(report: TrackerReport, arrival_ns: int) -> None:
        received.append((report, arrival_ns))
        if len(received) >= 30:
            got.set()

    with VrpnClient(port=server.port, on_report=on_report) as client:
        assert server.wait_for_clients(1, timeout=5)
        wait_until(lambda: client.state is ConnectionState.CONNECTED, 5, "connected")
        for i in range(10):
            for name in ("Base", "Tip", "Elbow"):
                server.publish(name, (i, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        assert got.wait(5)
        stats = client.stats
    names = [r.sender for r, _ in received]
    assert names[:3] == ["Base", "Tip", "Elbow"]
    assert [r.position[0] for r, _ in received if r.sender == "Tip"] == list(range(10))
    assert all(abs(t - time.time_ns()) < 5e9 for _, t in received)
    assert client.senders_seen == {"Base": 10, "Tip": 10, "Elbow": 10}
    assert stats.reports == 30 and stats.rejected == 0
    assert client.state is ConnectionState.STOPPED


def test_client_reconnects_when_the_server_restarts() -> None:
    states: list[ConnectionState] = []
    first = VrpnServer(port=0).start()
    port = first.port
    client = VrpnClient(
        port=port, on_state=lambda s, _d: states.append(s), backoff_min_s=0.05, backoff_max_s=0.2
    ).start()
    try:
        assert first.wait_for_clients(1, 5)
        first.publish("Tip", (1, 0, 0), (0, 0, 0, 1))
        reports = client.reports(timeout=5)
        assert next(reports)[0].position == (1.0, 0.0, 0.0)
        first.stop()
        wait_until(lambda: client.state is not ConnectionState.CONNECTED, 5, "disconnect seen")
        time.sleep(0.3)  # a few failed attempts while nothing listens
        assert "no VRPN connection" in client.last_error
        with VrpnServer(port=port) as second:
            assert second.wait_for_clients(1, 5)
            second.publish("Tip", (2, 0, 0), (0, 0, 0, 1))
            assert next(reports)[0].position == (2.0, 0.0, 0.0)
        assert client.stats.connects == 2 and client.stats.disconnects >= 1
    finally:
        client.stop()
    assert states.count(ConnectionState.CONNECTED) == 2
    assert ConnectionState.DISCONNECTED in states


def test_client_reports_a_server_that_is_not_vrpn() -> None:
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(4)
    stop = threading.Event()

    def http_server() -> None:
        listener.settimeout(0.1)
        while not stop.is_set():
            try:
                conn, _ = listener.accept()
            except TimeoutError:
                continue
            conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
            conn.close()

    thread = threading.Thread(target=http_server, daemon=True)
    thread.start()
    client = VrpnClient(port=listener.getsockname()[1], backoff_min_s=0.05).start()
    try:
        wait_until(lambda: client.stats.protocol_errors >= 2, 5, "protocol errors counted")
        assert "does not speak VRPN" in client.last_error
        assert "HTTP/1.1" in client.last_error
        assert client.state is not ConnectionState.CONNECTED
    finally:
        client.stop()
        stop.set()
        thread.join()
        listener.close()


class RawServer:
    """A TCP server that sends each new connection the next scripted byte string, then closes."""

    def __init__(self, payloads: list[bytes]) -> None:
        self.payloads = list(payloads)
        self.served = 0
        self.listener = socket.socket()
        self.listener.bind(("127.0.0.1", 0))
        self.listener.listen(8)
        self.listener.settimeout(0.1)
        self.port = self.listener.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self.listener.accept()
            except TimeoutError:
                continue
            with conn:
                if self.served < len(self.payloads):
                    conn.sendall(self.payloads[self.served])
                    conn.recv(24)  # the client's cookie
                    self.served += 1
                    time.sleep(0.02)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.listener.close()


def test_client_counts_damaged_messages_and_survives_a_broken_stream() -> None:
    good = codec.pack_message(1, 0, codec.pack_pos_quat(0, (1, 2, 3), (0, 0, 0, 1)))
    payload = b"".join(
        [
            codec.pack_cookie(),
            codec.pack_description(TYPE_DESCRIPTION, 0, POS_QUAT_TYPE),
            codec.pack_description(SENDER_DESCRIPTION, 1, "Tip"),
            codec.pack_message(1, 0, b"\0" * 16),  # short Pos_Quat: rejected
            codec.pack_message(2, SENDER_DESCRIPTION, struct.pack(">i", 500) + b"x"),  # rejected
            codec.pack_message(9, 0, b"\0" * 64),  # undescribed sender: unknown
            good,
            struct.pack(">iiiiiI", -4, 0, 0, 0, 0, 0),  # unframeable: protocol error
            good,
        ]
    )
    server = RawServer([payload, payload])
    client = VrpnClient(port=server.port, backoff_min_s=0.02, backoff_max_s=0.05).start()
    try:
        reports = client.reports(timeout=5)
        assert [next(reports)[0].position for _ in range(2)] == [(1.0, 2.0, 3.0)] * 2
        wait_until(lambda: client.stats.protocol_errors == 2, 5, "two broken streams")
        stats = client.stats
        assert (stats.rejected, stats.unknown, stats.reports, stats.connects) == (4, 2, 2, 2)
        assert "length -4" in client.last_error
        assert client.running
    finally:
        client.stop()
        server.close()


@settings(max_examples=15, deadline=None)
@given(st.lists(st.binary(min_size=0, max_size=300), min_size=1, max_size=3))
def test_fuzz_the_client_never_dies_on_garbage(garbage: list[bytes]) -> None:
    payloads = [codec.pack_cookie() + g for g in garbage]
    server = RawServer(payloads)
    client = VrpnClient(port=server.port, backoff_min_s=0.01, backoff_max_s=0.02).start()
    try:
        wait_until(lambda: client.stats.connects == len(payloads), 10, "every payload read")
        wait_until(lambda: client.state is not ConnectionState.CONNECTED, 5, "closed")
        assert client.running
        stats = client.stats
        assert stats.reports + stats.rejected + stats.unknown <= stats.messages
    finally:
        client.stop()
        server.close()
