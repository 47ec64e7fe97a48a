"""No DDS traffic leaves loopback: capture every other interface during a real exchange.

A raw AF_PACKET socket only listens (it sends nothing); it needs root, which CI has.
Every RTPS datagram carries the magic b"RTPS" at the start of its payload, so a frame
on eth0 holding it would be our DDS talking off the machine.
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import pytest

from harness import Probe
from softarm_common.ros import COMMAND_QOS
from softarm_msgs.msg import PressureCommand

ETH_P_ALL = 0x0003
NODES = Path(__file__).parent / "nodes"


def outside_interfaces() -> list[str]:
    """Interfaces other than loopback that are up."""
    names = []
    for _, name in socket.if_nameindex():
        state = Path(f"/sys/class/net/{name}/operstate")
        flags = Path(f"/sys/class/net/{name}/flags")
        up = state.exists() and state.read_text().strip() in ("up", "unknown")
        loopback = flags.exists() and int(flags.read_text(), 16) & 0x8
        if up and not loopback:
            names.append(name)
    return names


@pytest.mark.skipif(os.geteuid() != 0, reason="a raw capture needs root")
def test_a_dds_exchange_puts_no_rtps_packet_on_any_other_interface(launch, probe: Probe) -> None:
    captures = []
    # Loopback is captured too, as the control: the exchange must show up there.
    for name in ["lo", *outside_interfaces()]:
        capture = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
        capture.bind((name, 0))
        capture.setblocking(False)
        captures.append((name, capture))
    if len(captures) == 1:
        pytest.skip("no interface but loopback is up")
    try:
        launch.script(NODES / "pressure_echo.py")
        echoes = probe.subscribe(PressureCommand, "pressure_echo", COMMAND_QOS)
        publisher = probe.publisher(PressureCommand, "pressure_command", COMMAND_QOS)
        probe.wait_for_subscribers(publisher)
        deadline = time.monotonic() + 20
        while len(echoes.messages) < 20 and time.monotonic() < deadline:
            publisher.publish(PressureCommand())
            time.sleep(0.05)
        assert len(echoes.messages) >= 20  # discovery and data really happened
        frames: dict[str, int] = {}
        rtps: list[str] = []
        for name, capture in captures:
            while True:
                try:
                    frame = capture.recv(65535)
                except BlockingIOError:
                    break
                frames[name] = frames.get(name, 0) + 1
                if b"RTPS" in frame:
                    rtps.append(name)
        assert "lo" in rtps, f"the capture saw no RTPS on loopback either: {frames}"
        outside = sorted(set(rtps) - {"lo"})
        assert not outside, f"RTPS frames on {outside}: DDS left loopback"
    finally:
        for _, capture in captures:
            capture.close()
