"""Two machines on one network: ROS traffic crosses only when discovery is configured to.

The test makes two network namespaces joined by a veth pair (its own test hosts,
10.231.x.x inside this sandbox, torn down afterwards) and runs a talker in one and a
listener in the other. With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (the default
of env.sh, the tests, the demo and CI) nothing crosses; with ``SUBNET`` (multicast
discovery, a wired lab network) or ``LOCALHOST`` plus ``ROS_STATIC_PEERS`` (unicast to
a named peer, the choice for Wi-Fi) the listener hears the talker. docs/multi-machine.md
is the user's guide to these settings.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

NODES = Path(__file__).parent / "nodes"
#: The two hosts: (namespace, interface, address).
HOSTS = (("a", "10.231.0.1"), ("b", "10.231.0.2"))
LISTEN_S = 8.0

pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="network namespaces need root")


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


@pytest.fixture(scope="module")
def hosts() -> Iterator[dict[str, str]]:
    """Two namespaces named for this process, each with one veth end and loopback up."""
    tag = f"sa{os.getpid() % 100000}"
    names = {host: f"{tag}{host}" for host, _ in HOSTS}
    _ip("netns", "add", names["a"])
    try:
        _ip("netns", "add", names["b"])
        _ip("link", "add", f"{tag}va", "type", "veth", "peer", "name", f"{tag}vb")
        for host, address in HOSTS:
            namespace, device = names[host], f"{tag}v{host}"
            _ip("link", "set", device, "netns", namespace)
            _ip("-n", namespace, "addr", "add", f"{address}/24", "dev", device)
            _ip("-n", namespace, "link", "set", device, "up")
            _ip("-n", namespace, "link", "set", "lo", "up")
            # DDS discovery multicasts to 239.255.0.1: give it a route out of the veth.
            _ip("-n", namespace, "route", "add", "224.0.0.0/4", "dev", device)
        yield names
    finally:
        for namespace in names.values():
            subprocess.run(["ip", "netns", "del", namespace], check=False, capture_output=True)


def _exchange(hosts: dict[str, str], discovery: str, *, static_peers: bool = False) -> str:
    """Run the talker in a, the listener in b; return what the listener says."""
    base = {k: v for k, v in os.environ.items() if k != "ROS_STATIC_PEERS"}
    base["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery

    def run(host: str, *args: str, peer: str) -> tuple[list[str], dict[str, str]]:
        env = {**base, "ROS_STATIC_PEERS": peer} if static_peers else base
        command = ["ip", "netns", "exec", hosts[host], sys.executable, str(NODES / "chatter.py")]
        return [*command, *args], env

    talk, talk_env = run("a", "talk", str(LISTEN_S + 4), peer=HOSTS[1][1])
    listen, listen_env = run("b", "listen", str(LISTEN_S), peer=HOSTS[0][1])
    talker = subprocess.Popen(talk, env=talk_env, stdout=subprocess.DEVNULL)
    try:
        listener = subprocess.run(
            listen,
            env=listen_env,
            capture_output=True,
            text=True,
            timeout=LISTEN_S + 30,
            check=False,
        )
    finally:
        talker.kill()
        talker.wait(timeout=10)
    return listener.stdout.strip() or listener.stderr.strip()


def test_localhost_discovery_keeps_traffic_on_each_machine(hosts: dict[str, str]) -> None:
    assert _exchange(hosts, "LOCALHOST") == "silence"


def test_subnet_discovery_reaches_the_other_machine(hosts: dict[str, str]) -> None:
    assert _exchange(hosts, "SUBNET") == "heard"


def test_static_peers_reach_the_other_machine_without_multicast(hosts: dict[str, str]) -> None:
    assert _exchange(hosts, "LOCALHOST", static_peers=True) == "heard"
