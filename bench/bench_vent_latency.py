"""Vent latency: from the last command to the enable coil off at the board.

A real ``valve_bridge`` process drives a ``ValveBoard`` served from this process
over Modbus TCP on loopback; the board notes when (``time.monotonic``) a client
clears its enable coil.

1. Watchdog: one command, then silence; the time from publishing that command
   to coil-off, as a multiple of ``command_timeout_s`` (goal: at most 1.2x),
   for two timeouts at the default ``rate_hz``.
2. Shutdown: commands stream at 20 Hz; SIGINT or SIGTERM to the bridge; the
   time from the signal (and from the last command) to coil-off, ms.

Usage: ``source env.sh && python bench/bench_vent_latency.py [repeats]`` (default 5).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "213")

import numpy as np
from std_srvs.srv import SetBool

from softarm_common.ros import COMMAND_QOS, STATE_QOS, to_stamp
from softarm_msgs.msg import PressureCommand, ValveState
from softarm_sim.valve_board import ValveBoard

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from harness import Launcher, Probe, fresh_log_dir, wait_until  # noqa: E402 (tests/ is no package)

NS = "/softarm"
TIMEOUTS_S = (0.5, 2.0)
STREAM_PERIOD_S = 0.05


def command(probe: Probe, kpa: float) -> PressureCommand:
    """A command stamped now on the probe's clock."""
    msg = PressureCommand()
    msg.header.frame_id = "softarm_base"
    msg.header.stamp = to_stamp(probe.node.get_clock().now().nanoseconds)
    msg.pressure_kpa = [kpa] * 6
    return msg


def coil_off_after(board: ValveBoard, since_s: float, timeout_s: float) -> float:
    """Wait for the coil to go off after ``since_s``; return when it did (monotonic s)."""
    wait_until(
        lambda: (board.coil_off_s() or 0.0) > since_s and not board.enabled(),
        timeout_s,
        "coil off",
    )
    off = board.coil_off_s()
    assert off is not None
    return off


def watchdog(probe: Probe, launcher: Launcher, board: ValveBoard, repeats: int) -> dict:
    """Last command to coil-off over ``command_timeout_s``, per timeout."""
    ratios: dict[float, list[float]] = {}
    for timeout_s in TIMEOUTS_S:
        bridge = launcher.node(
            "softarm_driver",
            "valve_bridge",
            params={"port": board.port, "start_enabled": True, "command_timeout_s": timeout_s},
            namespace=NS,
        )
        publisher = probe.publisher(PressureCommand, f"{NS}/pressure_command", COMMAND_QOS)
        states = probe.subscribe(ValveState, f"{NS}/valve_state", STATE_QOS)
        probe.wait_for_subscribers(publisher)
        states.wait(lambda m: m.enabled, timeout=30)
        ratios[timeout_s] = []
        for k in range(repeats):
            if k:
                reply = probe.call(SetBool, f"{NS}/enable", SetBool.Request(data=True))
                assert reply.success, reply.message
            sent = time.monotonic()
            publisher.publish(command(probe, 50.0))
            wait_until(board.enabled, 10, "coil on")
            off = coil_off_after(board, sent, timeout_s * 3 + 5)
            ratios[timeout_s].append((off - sent) / timeout_s)
        bridge.stop()
        probe.node.destroy_publisher(publisher)
    return ratios


def shutdown(
    probe: Probe, launcher: Launcher, board: ValveBoard, signum: int, repeats: int
) -> tuple[list[float], list[float]]:
    """Signal to coil-off and last command to coil-off, ms."""
    from_signal, from_command = [], []
    publisher = probe.publisher(PressureCommand, f"{NS}/pressure_command", COMMAND_QOS)
    for _ in range(repeats):
        bridge = launcher.node(
            "softarm_driver",
            "valve_bridge",
            params={"port": board.port, "start_enabled": True},
            namespace=NS,
        )
        states = probe.subscribe(ValveState, f"{NS}/valve_state", STATE_QOS)
        probe.wait_for_subscribers(publisher)
        states.wait(lambda m: m.enabled, timeout=30)
        began = time.monotonic()
        while not board.enabled() or time.monotonic() - began < 0.5:
            publisher.publish(command(probe, 40.0))
            time.sleep(STREAM_PERIOD_S)
        publisher.publish(command(probe, 40.0))
        last = time.monotonic()
        time.sleep(0.01)
        signalled = time.monotonic()
        bridge.send(signum)
        off = coil_off_after(board, signalled, 15)
        assert bridge.stop(signum) == 0
        from_signal.append((off - signalled) * 1e3)
        from_command.append((off - last) * 1e3)
    probe.node.destroy_publisher(publisher)
    return from_signal, from_command


def summary(values: list[float], unit: str) -> str:
    """Median and worst of ``values``."""
    return f"median {np.median(values):7.3f}{unit}   worst {max(values):7.3f}{unit}"


def main() -> None:
    repeats = int(sys.argv[1]) if len(sys.argv) > 1 else 5
    launcher = Launcher(fresh_log_dir("bench-vent-latency"))
    probe = Probe("bench_vent_latency")
    try:
        with ValveBoard() as board:
            ratios = watchdog(probe, launcher, board, repeats)
            signals = {
                name: shutdown(probe, launcher, board, signum, repeats)
                for name, signum in (("SIGINT", signal.SIGINT), ("SIGTERM", signal.SIGTERM))
            }
    finally:
        launcher.stop_all()
        probe.close()
    print(f"vent latency, {repeats} repeats each, valve_bridge at its default rate_hz (20)")
    for timeout_s, values in ratios.items():
        verdict = "ok" if max(values) <= 1.2 else "ABOVE the 1.2x goal"
        print(
            f"  watchdog, command_timeout_s={timeout_s:<4g} last command -> coil off  "
            f"{summary(values, ' x')}   ({verdict})"
        )
    for name, (from_signal, from_command) in signals.items():
        print(f"  {name:<8} signal -> coil off        {summary(from_signal, ' ms')}")
        print(f"  {name:<8} last command -> coil off  {summary(from_command, ' ms')}")


if __name__ == "__main__":
    main()
