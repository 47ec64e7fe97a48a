"""The VRPN client against peers that mislead: silent, quiet, talking nonsense, too many names.

Each peer is a real TCP server on 127.0.0.1 (a raw socket, or our ``VrpnServer``).
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable, Iterator

import pytest

from softarm_mocap.vrpn import ConnectionState, VrpnClient, VrpnServer
from softarm_mocap.vrpn.codec import (
    POS_QUAT_TYPE,
    SENDER_DESCRIPTION,
    TYPE_DESCRIPTION,
    pack_cookie,
    pack_description,
    pack_message,
    pack_pos_quat,
)

POSE = ((0.1, 0.2, 0.3), (0.0, 0.0, 0.0, 1.0))


def _wait(condition: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


class RawPeer:
    """Accepts connections on 127.0.0.1 and runs ``talk(sock)`` for each, counting them."""

    def __init__(self, talk: Callable[[socket.socket], None]) -> None:
        self._talk = talk
        self.accepted = 0
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.settimeout(0.1)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return self._listener.getsockname()[1]

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                sock, _ = self._listener.accept()
            except TimeoutError:
                continue
            self.accepted += 1
            threading.Thread(target=self._run, args=(sock,), daemon=True).start()

    def _run(self, sock: socket.socket) -> None:
        try:
            self._talk(sock)
        except OSError:
            pass
        finally:
            sock.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self._listener.close()


@pytest.fixture
def peer() -> Iterator[Callable[[Callable[[socket.socket], None]], RawPeer]]:
    peers: list[RawPeer] = []

    def make(talk: Callable[[socket.socket], None]) -> RawPeer:
        peers.append(RawPeer(talk))
        return peers[-1]

    yield make
    for made in peers:
        made.close()


def _one_report() -> bytes:
    return (
        pack_description(TYPE_DESCRIPTION, 0, POS_QUAT_TYPE)
        + pack_description(SENDER_DESCRIPTION, 0, "arm_tip")
        + pack_message(0, 0, pack_pos_quat(0, *POSE))
    )


def test_half_a_message_then_silence_is_dropped_and_reconnected(peer) -> None:
    def talk(sock: socket.socket) -> None:
        sock.sendall(
            pack_cookie() + _one_report() + pack_message(0, 0, pack_pos_quat(0, *POSE))[:30]
        )
        time.sleep(30)  # a hung mocap computer: the socket stays open, nothing more comes

    server = peer(talk)
    client = VrpnClient(port=server.port, read_timeout_s=1.0, backoff_min_s=0.1).start()
    try:
        assert _wait(lambda: client.stats.reports == 1, 5)
        assert _wait(lambda: server.accepted >= 2, 5), "never left the silent connection"
        assert client.stats.silent_drops >= 1
        assert "sent nothing for" in client.last_error
    finally:
        client.stop()


def test_a_quiet_server_that_answers_pings_stays_connected() -> None:
    with VrpnServer(port=0) as server:
        client = VrpnClient(port=server.port, read_timeout_s=0.6).start()
        try:
            assert server.wait_for_clients(1, timeout=5)
            assert _wait(lambda: server.publish("arm_tip", *POSE) and client.stats.reports, 5)
            time.sleep(2.5)  # four timeouts without a report: only the pongs keep it up
            assert client.state is ConnectionState.CONNECTED
            assert client.stats.connects == 1 and client.stats.silent_drops == 0
        finally:
            client.stop()


def test_nonsense_after_the_cookie_backs_off_instead_of_hammering(peer) -> None:
    def talk(sock: socket.socket) -> None:
        sock.sendall(pack_cookie() + os.urandom(64) * 4)
        time.sleep(0.5)

    server = peer(talk)
    client = VrpnClient(port=server.port, backoff_min_s=0.1, backoff_max_s=5.0).start()
    try:
        time.sleep(4.0)
    finally:
        client.stop()
    # 0.1 + 0.2 + 0.4 + 0.8 + 1.6 s of backoff fit in 4 s: at most six tries, not forty.
    assert 2 <= server.accepted <= 6, server.accepted
    assert client.stats.protocol_errors + client.stats.disconnects >= 2


def test_thousands_of_sender_names_are_bounded() -> None:
    with VrpnServer(port=0) as server:
        client = VrpnClient(port=server.port, max_senders=16).start()
        try:
            assert server.wait_for_clients(1, timeout=5)
            for i in range(3000):
                server.publish(f"body_{i}", *POSE)
            assert _wait(lambda: client.stats.ignored_senders >= 3000 - 16, 10)
            assert len(client.senders_seen) == 16
        finally:
            client.stop()
