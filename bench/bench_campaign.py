"""A lock-step data collection campaign through ROS: wall time, and where it goes.

``sim_campaign.yaml`` (recorder, fake_hardware in lock-step, collector) runs a campaign
of ``frames`` frames, as ``make demo`` does. Where the time goes: each process's CPU
time over the run (read from the processes while they run), and the wall time of
the whole run, the nodes' start-up (a few seconds) included. The baseline, in the
same run, is the same campaign with every node under the single-threaded executor
(every node before executors were chosen); the bags of both must give the same
dataset, which is checked.

Usage: ``python bench/bench_campaign.py [frames]`` (default 13000).
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import time
from pathlib import Path

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", "234")

import numpy as np
import psutil

from softarm_bringup.supervisor import Supervisor, load_config
from softarm_ik.data.dataset import from_bags

NODES = ("recorder", "fake_hardware", "collector")


class CpuWatch:
    """Polls this process's children: the last CPU time seen of each, by node label."""

    def __init__(self) -> None:
        self.cpu_s: dict[int, float] = {}
        self.names: dict[int, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.2):
            for child in psutil.Process().children(recursive=True):
                try:
                    times = child.cpu_times()
                    command = " ".join(child.cmdline())
                except psutil.Error:
                    continue
                self.cpu_s[child.pid] = times.user + times.system
                self.names.setdefault(
                    child.pid, next((n for n in NODES if f"/{n} " in command), "other")
                )

    def stop(self) -> dict[str, float]:
        """Stop polling; CPU seconds per node."""
        self._stop.set()
        self._thread.join(2)
        totals: dict[str, float] = {}
        for pid, seconds in self.cpu_s.items():
            totals[self.names[pid]] = totals.get(self.names[pid], 0.0) + seconds
        return totals


def campaign(out: Path, name: str, frames: int, executor: str | None) -> dict[str, float]:
    """Run one campaign into ``out/name``; its wall time and CPU seconds per node."""
    overrides = {
        "recorder": {"output_dir": str(out), "name": name},
        "collector": {"n_frames": frames},
    }
    if executor is not None:
        for node in NODES:
            overrides.setdefault(node, {})["executor"] = executor
    specs = load_config("sim_campaign", overrides)
    watch = CpuWatch()
    start = time.monotonic()
    Supervisor(specs, out / "logs" / name).run()
    figures = {"wall": time.monotonic() - start}
    figures.update(watch.stop())
    return figures


def main() -> None:
    frames = int(sys.argv[1]) if len(sys.argv) > 1 else 13000
    out = Path(tempfile.mkdtemp(prefix="bench-campaign-"))
    runs = {
        "every node single-threaded (baseline)": campaign(out, "single", frames, "single"),
        "each node's own executor": campaign(out, "own", frames, None),
    }
    print(f"{frames}-frame lock-step campaign (sim_campaign.yaml), wall and CPU seconds:")
    print(f"  {'':<40} {'wall':>7} " + " ".join(f"{n:>14}" for n in NODES))
    for label, f in runs.items():
        cpu = " ".join(f"{f.get(n, 0.0):>14.1f}" for n in NODES)
        print(f"  {label:<40} {f['wall']:>7.1f} {cpu}")
    single, own = runs.values()
    print(f"ratio own / single-threaded wall time: {own['wall'] / single['wall']:.2f}")
    a, b = from_bags([out / "single"]), from_bags([out / "own"])
    same = all(
        np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True)
        for f in ("time_s", "commanded_kpa", "measured_kpa", "tip_position_m", "valid")
    )
    print(f"both bags give the same dataset ({len(a)} frames): {same}")


if __name__ == "__main__":
    main()
