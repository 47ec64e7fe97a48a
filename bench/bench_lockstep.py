"""Lock-step throughput of fake_hardware: 3-s periods and messages per wall second.

A command source in this process publishes the next ``pressure_command`` as soon
as ``/clock`` reaches the end of the current period (the lock-step contract), and
counts what fake_hardware publishes (valve_state, tip_pose reliable, /clock). The
baseline, in the same run, is a bare command round trip: this process publishes a
``PressureCommand`` and waits for its echo from a minimal rclpy node in another
process, which is the least one lock-step period can cost.

Usage: ``python bench/bench_lockstep.py [periods]`` (default 400).
"""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock

from softarm_common.ros import COMMAND_QOS, STATE_QOS, from_stamp
from softarm_msgs.msg import PressureCommand, ValveState

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from harness import Launcher, Probe, fresh_log_dir  # noqa: E402 (tests/ is not a package)

PERIOD_S = 3.0
START_S = 1.0


def lockstep(probe: Probe, periods: int) -> tuple[float, dict[str, int]]:
    """Run ``periods`` lock-step periods; return wall seconds and messages received."""
    counts = {"valve_state": 0, "tip_pose": 0, "/clock": 0}
    reached = threading.Event()
    target = [0]

    def on_clock(msg: Clock) -> None:
        counts["/clock"] += 1
        if from_stamp(msg.clock) >= target[0]:
            reached.set()

    def counter(name: str):
        def count(_msg: object) -> None:
            counts[name] += 1

        return count

    probe.node.create_subscription(Clock, "/clock", on_clock, 10)
    probe.node.create_subscription(
        ValveState, "/softarm/valve_state", counter("valve_state"), STATE_QOS
    )
    probe.node.create_subscription(
        PoseStamped, "/softarm/tip_pose", counter("tip_pose"), STATE_QOS
    )
    publisher = probe.publisher(PressureCommand, "/softarm/pressure_command", COMMAND_QOS)
    probe.wait_for_subscribers(publisher)
    target[0] = round(START_S * 1e9)
    if not reached.wait(20):
        raise TimeoutError("no /clock from fake_hardware")
    msg = PressureCommand()
    start = time.perf_counter()
    for k in range(periods):
        msg.pressure_kpa = [float((37 * k + 50 * i) % 250) for i in range(6)]
        reached.clear()
        target[0] = round((START_S + (k + 1) * PERIOD_S) * 1e9)
        publisher.publish(msg)
        if not reached.wait(20):
            raise TimeoutError(f"period {k} did not end")
    elapsed = time.perf_counter() - start
    time.sleep(0.5)  # let the last period's samples arrive before counting
    return elapsed, dict(counts)


def round_trips(probe: Probe, count: int) -> float:
    """Wall seconds for ``count`` command round trips through a bare echo node."""
    echoed = threading.Event()
    probe.node.create_subscription(
        PressureCommand, "pressure_echo", lambda _m: echoed.set(), COMMAND_QOS
    )
    publisher = probe.publisher(PressureCommand, "pressure_command", COMMAND_QOS)
    probe.wait_for_subscribers(publisher)
    msg = PressureCommand()
    while not echoed.is_set():  # the echo's publisher matches a moment later
        publisher.publish(msg)
        echoed.wait(0.1)
    start = time.perf_counter()
    for _ in range(count):
        echoed.clear()
        publisher.publish(msg)
        if not echoed.wait(20):
            raise TimeoutError("echo lost")
    return time.perf_counter() - start


def main(argv: list[str]) -> int:
    """Print lock-step periods/s and messages/s beside the bare round-trip rate."""
    periods = int(argv[1]) if len(argv) > 1 else 400
    # Before any DDS participant exists: loopback only, a domain of our own.
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("ROS_DOMAIN_ID", str(200 + os.getpid() % 30))
    launcher = Launcher(fresh_log_dir("bench-lockstep"))
    probe = Probe("bench_lockstep")
    try:
        launcher.node(
            "softarm_sim",
            "fake_hardware",
            params={"lockstep": True, "pose_reliable": True},
            namespace="/softarm",
        )
        launcher.script(ROOT / "tests" / "nodes" / "pressure_echo.py")
        elapsed, counts = lockstep(probe, periods)
        bare = round_trips(probe, periods)
    finally:
        launcher.stop_all()
        probe.close()
    received = sum(counts.values())
    print(f"lock-step: {periods} periods of {PERIOD_S:g} s in {elapsed:.2f} s wall")
    print(f"  {periods / elapsed:,.0f} periods/s = {periods * PERIOD_S / elapsed:,.0f}x real time")
    print(f"  {received / elapsed:,.0f} messages/s received ({counts})")
    print(f"bare command round trip: {periods / bare:,.0f} round trips/s")
    print(f"ratio lock-step periods/s to bare round trips/s: {bare / elapsed:.3f}")
    frames = 13_000
    print(f"a {frames}-frame campaign would take about {frames * elapsed / periods:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
