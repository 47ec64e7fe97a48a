"""The real-arm node set at real rates: each process's CPU and memory, and mocap latency.

The nodes of ``real_arm_tracking.yaml`` run in real time, as on the wearable computer:
``valve_bridge`` at 50 Hz against ``fake_valve_board`` (the Modbus board's stand-in),
``mocap_node`` taking the tip and base bodies at 360 Hz from a VRPN server in this
process (the XINGYING stand-in), the ``recorder`` recording the run's topics, and
``ik_controller`` tracking a circle in closed loop at the 3-s cadence with a small model
trained here. After a warm-up, each process's CPU time and resident memory (RSS) are
read over a window of ``seconds`` (RSS, and PSS, which splits the shared libraries
every process maps among them; and how fast RSS grew over the window, in MB an hour:
a leak shows there long before a ten-hour run runs out of memory, given a window of
several minutes); meanwhile a probe process stamps each ``tip_pose`` on
arrival (raw, under the events executor, as ik_controller takes it) against the
server's send time: the mocap path's latency with the rest of the node set beside it.
The probe has a process of its own so that neither its executor nor the VRPN server's
thread here holds the other's interpreter. The hardware stand-ins and the probe are
reported, not counted.

The set runs twice in this process: first the baseline (every node under the
single-threaded executor, the recorder taking each message as it arrives, as before
executors were chosen and the take timer came), then with each node's own defaults
(its executor, the recorder's take timer). The goal for our processes together is
<= 25 % of one core and <= 300 MB.

Usage: ``python bench/bench_node_set.py [seconds]`` (default 60). (``--probe FILE`` runs
the probe: it writes the arrivals to ``FILE`` when stopped.)
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "233")

import numpy as np
import psutil

from softarm_common.launching import find_executable, node_command, write_params_file
from softarm_mocap.vrpn import FrameReport, VrpnServer

ROOT = Path(__file__).resolve().parents[1]
NS = "/softarm"
MOCAP_HZ = 360.0
WARM_UP_S = 8.0
#: Our nodes: (package, executable, parameters beyond the common ones).
OURS = ("recorder", "valve_bridge", "mocap_node", "ik_controller")
TIP = (0.0, 0.0, 0.25)


def train_model(path: Path) -> Path:
    """A small f+c model of the packaged simulated arm (its quality does not matter)."""
    import torch

    from softarm_ik.data.dataset import from_simulation
    from softarm_ik.learn import train

    torch.set_num_threads(1)
    dataset = from_simulation(None, 600, seed=3)
    config = train.TrainConfig(epochs=2, min_train_windows=32, min_val_windows=8)
    trained = train.train([dataset], ["sim"], config, dataset.arm_config, log=lambda _m: None)
    return train.save(trained, path)


def node_params(model: Path, board_port: int, vrpn_port: int, out: Path) -> dict[str, dict]:
    """Each process's parameters, as real_arm_tracking.yaml sets them (ports are ours)."""
    return {
        "fake_valve_board": {"port": board_port},
        "recorder": {
            "output_dir": str(out),
            "name": "node_set",
            "topics": [
                "pressure_command",
                "valve_state",
                "tip_pose",
                "controller_state",
                "mapped_path",
                "target",
            ],
        },
        "valve_bridge": {
            "accept_unstamped_commands": False,
            "transport": "tcp",
            "host": "127.0.0.1",
            "port": board_port,
            "rate_hz": 50.0,
            "start_enabled": True,
        },
        "mocap_node": {
            "host": "127.0.0.1",
            "port": vrpn_port,
            "tip_body": "arm_tip",
            "base_body": "arm_base",
            "expected_rate_hz": MOCAP_HZ,
        },
        "ik_controller": {
            "model": str(model),
            "trajectory": "circle",
            "closed_loop": True,
            "n_steps": 1000,
            "wait_for_recorder": True,
        },
    }


PACKAGES = {
    "fake_valve_board": "softarm_sim",
    "recorder": "softarm_bag",
    "valve_bridge": "softarm_driver",
    "mocap_node": "softarm_mocap",
    "ik_controller": "softarm_ik",
}


class Poses:
    """A VRPN server sending frames of the base and tip bodies at ``MOCAP_HZ``, with send times."""

    def __init__(self) -> None:
        self.server = VrpnServer(port=0).start()
        self.sent_ns: dict[int, int] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> Poses:
        """Start sending."""
        self._thread.start()
        return self

    def _run(self) -> None:
        period = 1.0 / MOCAP_HZ
        start = time.monotonic()
        i = 0
        while not self._stop.is_set():
            delay = start + i * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            # One write a frame, as a VRPN server sends its trackers' packed reports. The
            # index rides in the tip's y (0.1 um a step: invisible to the controller).
            frame = [
                FrameReport("arm_base", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)),
                FrameReport("arm_tip", (TIP[0], TIP[1] + i * 1e-7, TIP[2]), (0.0, 0.0, 0.0, 1.0)),
            ]
            self.sent_ns[i] = time.time_ns()
            self.server.publish_frame(frame)
            i += 1

    def stop(self) -> None:
        """Stop sending and close the server."""
        self._stop.set()
        self._thread.join(5)
        self.server.stop()


#: The baseline's parameters: single-threaded executors, no take timer.
BASELINE = {
    **{name: {"executor": "single"} for name in OURS},
    "recorder": {"executor": "single", "take_period_s": 0.0},
}


def run_set(
    overrides: Mapping[str, Mapping[str, Any]], model: Path, seconds: float
) -> tuple[dict[str, dict[str, float]], np.ndarray, int]:
    """Run the set once; per process CPU % of one core and RSS MB, and tip latencies (ms)."""
    out = Path(tempfile.mkdtemp(prefix="bench-node-set-"))
    poses = Poses().start()
    board_port = free_port()
    params = node_params(model, board_port, poses.server.port, out)
    processes: dict[str, subprocess.Popen] = {}
    arrivals = out / "arrivals.npy"
    probe = subprocess.Popen(
        [sys.executable, __file__, "--probe", str(arrivals)],
        stdout=(out / "probe.log").open("w"),
        stderr=subprocess.STDOUT,
    )
    try:
        for name in ("fake_valve_board", *OURS):
            values: dict[str, Any] = {**params[name], **overrides.get(name, {})}
            file = write_params_file(out / f"{name}.yaml", values)
            exe = find_executable(
                PACKAGES[name], name, prefixes=[ROOT / "install" / PACKAGES[name]]
            )
            processes[name] = subprocess.Popen(
                node_command([exe], namespace=NS, params_file=file),
                stdout=(out / f"{name}.log").open("w"),
                stderr=subprocess.STDOUT,
            )
            if name == "fake_valve_board":
                time.sleep(1.0)  # the bridge connects at start
        time.sleep(WARM_UP_S)
        for name, process in processes.items():
            if process.poll() is not None:
                sys.exit(f"{name} exited with {process.returncode}: see {out}/{name}.log")
        handles = {name: psutil.Process(p.pid) for name, p in processes.items()}
        before = {name: h.cpu_times() for name, h in handles.items()}
        rss_before = {name: h.memory_info().rss for name, h in handles.items()}
        window_ns = (time.time_ns(), 0)
        start = time.monotonic()
        time.sleep(seconds)
        elapsed = time.monotonic() - start
        window_ns = (window_ns[0], time.time_ns())
        figures = {}
        for name, handle in handles.items():
            after = handle.cpu_times()
            busy = (after.user + after.system) - (before[name].user + before[name].system)
            memory = handle.memory_full_info()
            figures[name] = {
                "cpu_pct": 100.0 * busy / elapsed,
                "rss_mb": memory.rss / 1e6,
                "pss_mb": memory.pss / 1e6,
                "rss_growth_mb_per_h": (memory.rss - rss_before[name]) / 1e6 * 3600.0 / elapsed,
            }
        sent = int(seconds * MOCAP_HZ)
    finally:
        for process in processes.values():
            process.send_signal(signal.SIGINT)
        for process in processes.values():
            try:
                process.wait(30)
            except subprocess.TimeoutExpired:
                process.kill()
        probe.send_signal(signal.SIGINT)
        probe.wait(30)
        poses.stop()
    latencies = [
        arrived - poses.sent_ns[index]
        for index, arrived in np.load(arrivals).tolist()
        if index in poses.sent_ns and window_ns[0] <= poses.sent_ns[index] < window_ns[1]
    ]
    return figures, np.asarray(latencies) * 1e-6, sent


def run_probe(path: Path) -> None:
    """Stamp each ``tip_pose`` on arrival until SIGINT; write (index, arrival ns) to ``path``."""
    import rclpy
    from geometry_msgs.msg import PoseStamped
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    from softarm_common.cdr import header_and_doubles
    from softarm_common.ros import POSE_QOS

    got: list[tuple[int, int]] = []

    def on_tip(data: bytes) -> None:
        now = time.time_ns()
        y = header_and_doubles(data, 2)[1][1]
        got.append((round((y - TIP[1]) * 1e7), now))

    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("bench_node_set_probe")
    node.create_subscription(PoseStamped, f"{NS}/tip_pose", on_tip, POSE_QOS, raw=True)
    # The events executor, as ik_controller (the set's own consumer of tip_pose) runs:
    # the single-threaded one spends 0.1 to 0.2 ms of Python on each wake before the
    # callback, which is the probe's latency, not the mocap path's.
    spinner = EventsExecutor()
    spinner.add_node(node)
    while not stop.is_set():
        spinner.spin_once(timeout_sec=0.05)
    np.save(path, np.asarray(got, dtype=np.int64).reshape(-1, 2))
    node.destroy_node()
    rclpy.try_shutdown()


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def report(
    title: str, figures: dict[str, dict[str, float]], latency: np.ndarray, sent: int
) -> float:
    """Print one run's table; return our processes' total CPU %."""
    print(title)
    print(
        f"  {'process':<18} {'CPU % of a core':>16} {'RSS MB':>8} {'PSS MB':>8} "
        f"{'RSS growth MB/h':>16}"
    )
    for name, f in figures.items():
        mark = "" if name in OURS else " (stand-in, not counted)"
        print(
            f"  {name:<18} {f['cpu_pct']:>16.1f} {f['rss_mb']:>8.0f} {f['pss_mb']:>8.0f} "
            f"{f['rss_growth_mb_per_h']:>16.1f}{mark}"
        )
    keys = ("cpu_pct", "rss_mb", "pss_mb", "rss_growth_mb_per_h")
    cpu, rss, pss, growth = (sum(figures[n][k] for n in OURS) for k in keys)
    print(
        f"  {'ours, together':<18} {cpu:>16.1f} {rss:>8.0f} {pss:>8.0f} {growth:>16.1f}"
        "   (goal <= 25 % and <= 300 MB)"
    )
    if len(latency):
        print(
            f"  tip_pose latency from the VRPN send, {len(latency)}/{sent} poses: "
            f"median {np.median(latency):.3f} ms, p99 {np.percentile(latency, 99):.3f} ms"
        )
    return cpu


def main() -> None:
    if sys.argv[1:2] == ["--probe"]:
        run_probe(Path(sys.argv[2]))
        return
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 60.0
    model = train_model(Path(tempfile.mkdtemp(prefix="bench-node-set-model-")) / "model.npz")
    base = report(
        "single-threaded, recorder taking each message (baseline)",
        *run_set(BASELINE, model, seconds),
    )
    chosen = report("each node's own defaults", *run_set({}, model, seconds))
    print(f"ratio own defaults / baseline CPU: {chosen / base:.2f}")


if __name__ == "__main__":
    main()
