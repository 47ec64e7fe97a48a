"""Valve bridge benchmark: command-to-register latency beside a bare pymodbus round trip.

1. Bridge: this process publishes a ``PressureCommand`` to a real ``valve_bridge``
   process and waits until the new setpoints are in the holding registers of a
   ``ValveBoard`` served from this process over Modbus TCP on loopback; the time
   from publish to the register write is one sample (DDS, the safety step, the
   link's worker thread and one Modbus write).
2. Baseline, same run, same board: a bare pymodbus ``ModbusTcpClient`` doing
   ``write_registers`` of six setpoints and ``read_holding_registers`` back. It
   writes the setpoints the bridge last wrote, so the board's state never changes
   under the bridge.
3. The floor, same run, a second board: a process of this file (``--floor PORT``)
   whose only callback takes the ``PressureCommand`` under the events executor, as the
   bridge does, and writes its counts with pymodbus from there: what any Python node
   fed over DDS pays before the bridge's own checks, its link thread and its reads.

The three alternate, one sample of each in turn, with the bridge and this process's
ROS node running throughout: a change in the shared machine's load between the two
halves of a run cannot make the ratio (earlier, each half ran for a few seconds on
its own, and the ratio of one run to the next moved by half).

Each command is stamped with the publishing node's clock, as a command source
stamps it, so the bridge's stamp check is on the measured path.

Usage: ``source env.sh && python bench/bench_valve_bridge.py [samples] [executor]``
(default 300 samples; ``executor`` is the bridge's ``executor`` parameter, default
the node's own: compare ``single`` against it).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "212")

import numpy as np
from pymodbus.client import ModbusTcpClient

from softarm_common.ros import COMMAND_QOS, STATE_QOS
from softarm_msgs.msg import PressureCommand, ValveState
from softarm_sim.valve_board import ValveBoard

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from harness import Launcher, Probe, fresh_log_dir  # noqa: E402 (tests/ is not a package)

#: Between samples, s: long enough that commands never queue, drawn at random so the
#: samples cannot lock onto the phase of the bridge's own 50 Hz tick and link cycle.
GAP_S = (0.005, 0.015)
WARMUP = 10  # samples of each kind not counted: the first ones warm up DDS and the link


def percentiles(samples_s: list[float]) -> tuple[float, float]:
    """Median and 99th percentile, in milliseconds."""
    ms = np.asarray(samples_s) * 1e3
    return float(np.median(ms)), float(np.percentile(ms, 99))


def command_to_register(
    probe: Probe, publisher: object, msg: PressureCommand, board: ValveBoard, expected: list[int]
) -> float:
    """Stamp and publish ``msg``; seconds until ``board`` holds ``expected``."""
    msg.header.stamp = probe.node.get_clock().now().to_msg()
    start = time.perf_counter()
    publisher.publish(msg)
    if not board.wait_for_setpoints(expected, timeout=5.0):
        raise RuntimeError(f"{expected} never reached the registers of {board.where()}")
    return time.perf_counter() - start


def run_floor(port: int) -> int:
    """The floor's node until SIGINT: each command's counts written from its callback."""
    from rclpy.node import Node

    from softarm_common.ros import run_node

    class Floor(Node):
        def __init__(self) -> None:
            super().__init__("valve_floor")
            self.client = ModbusTcpClient("127.0.0.1", port=port, timeout=1.0, retries=0)
            if not self.client.connect():
                raise RuntimeError(f"floor: cannot connect to 127.0.0.1:{port}")
            self.create_subscription(
                PressureCommand, "pressure_command", self.on_command, COMMAND_QOS
            )

        def on_command(self, msg: PressureCommand) -> None:
            counts = [round(kpa * 100) for kpa in msg.pressure_kpa]
            self.client.write_registers(0, counts, device_id=1)

        def close(self) -> None:
            self.client.close()

    # The bridge's own plumbing: run_node, the events executor.
    return run_node(Floor, sys.argv[:1] + sys.argv[3:], executor="events")


def measure(
    board: ValveBoard, floor_board: ValveBoard, samples: int, executor: str | None
) -> tuple[list[float], list[float], list[float]]:
    """(bridge, bare, floor) latencies in seconds, ``samples`` of each, taken in turn."""
    launcher = Launcher(fresh_log_dir("bench-valve-bridge"))
    probe = Probe("bench_valve_bridge")
    client = ModbusTcpClient("127.0.0.1", port=board.port, timeout=1.0, retries=0)
    params: dict[str, object] = {
        "port": board.port,
        "start_enabled": True,
        "slew_rate_kpa_per_s": 1.0e6,
        "rate_hz": 50.0,
    }
    if executor is not None:
        params["executor"] = executor
    try:
        launcher.node("softarm_driver", "valve_bridge", params=params, namespace="/softarm")
        launcher.script(Path(__file__), "--floor", str(floor_board.port), namespace="/floor")
        publisher = probe.publisher(PressureCommand, "/softarm/pressure_command", COMMAND_QOS)
        floor_publisher = probe.publisher(PressureCommand, "/floor/pressure_command", COMMAND_QOS)
        states = probe.subscribe(ValveState, "/softarm/valve_state", STATE_QOS)
        probe.wait_for_subscribers(publisher)
        probe.wait_for_subscribers(floor_publisher)
        states.wait(lambda m: m.enabled, timeout=30)
        if not client.connect():
            raise RuntimeError(f"bare client: cannot connect to {board.where()}")
        bridge, bare, floor = [], [], []
        gaps = np.random.default_rng(0).uniform(*GAP_S, size=(samples + WARMUP, 3))
        for k in range(samples + WARMUP):
            kpa = 1.0 + (k % 200) * 0.5
            msg = PressureCommand()
            msg.header.frame_id = "softarm_base"
            msg.pressure_kpa = [kpa] * 6
            expected = [round(kpa * 100)] * 6
            elapsed = command_to_register(probe, publisher, msg, board, expected)
            time.sleep(gaps[k, 0])
            start = time.perf_counter()
            client.write_registers(0, expected, device_id=1)
            back = client.read_holding_registers(0, count=6, device_id=1).registers
            bare_elapsed = time.perf_counter() - start
            if back != expected:
                raise RuntimeError(f"sample {k}: bare read back {back}, wrote {expected}")
            time.sleep(gaps[k, 1])
            floor_elapsed = command_to_register(probe, floor_publisher, msg, floor_board, expected)
            if k >= WARMUP:
                bridge.append(elapsed)
                bare.append(bare_elapsed)
                floor.append(floor_elapsed)
            time.sleep(gaps[k, 2])
        return bridge, bare, floor
    finally:
        client.close()
        launcher.stop_all()
        probe.close()


def main() -> None:
    if sys.argv[1:2] == ["--floor"]:
        sys.exit(run_floor(int(sys.argv[2])))
    samples = int(sys.argv[1]) if len(sys.argv) > 1 else 300
    executor = sys.argv[2] if len(sys.argv) > 2 else None
    with ValveBoard() as board, ValveBoard() as floor_board:
        bridge, bare, floor = measure(board, floor_board, samples, executor)
    figures = {
        "bridge": percentiles(bridge),
        "bare": percentiles(bare),
        "floor": percentiles(floor),
    }
    labels = {
        "bridge": "bridge command-to-register",
        "bare": "bare pymodbus write+read",
        "floor": "floor: DDS, callback, write",
    }
    print(
        f"valve bridge, {samples} samples, executor {executor or 'the node default'}: "
        "PressureCommand publish -> holding registers, in turn with the bare round trip "
        "and the floor"
    )
    for name, (median, p99) in figures.items():
        print(f"  {labels[name]:29s} median {median:7.3f} ms   p99 {p99:7.3f} ms")
    for over, under in (("bridge", "bare"), ("floor", "bare"), ("bridge", "floor")):
        (over_med, over_p99), (under_med, under_p99) = figures[over], figures[under]
        label = f"ratio {over} / {under}"
        ratios = f"median {over_med / under_med:7.2f} x   p99 {over_p99 / under_p99:7.2f} x"
        print(f"  {label:29s} {ratios}")


if __name__ == "__main__":
    main()
