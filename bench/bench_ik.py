"""Dual LSTM costs: training time, per-step inverse latency, and the runtime's memory.

1. Training: ``softarm_train``'s loop on a 13,000-frame simulated campaign (the paper's
   size), loss set f+c, default epochs and early stopping, one thread. Baseline in the
   same run: simulating that campaign (``from_simulation``).
2. Latency of one inverse step (G for one target, from a 3-step history): the numpy
   runtime (``ControllerSession.command``) beside torch (``InverseModel`` under ``no_grad``, one
   thread, float32), same model, same inputs; median and 99th percentile.
3. Resident memory (RSS) of a fresh process that loads the model with the runtime and
   runs a step, beside one that also imports torch and loads the torch networks.

Usage: ``python bench/bench_ik.py [frames] [latency_steps]`` (defaults 13000, 3000).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from softarm_ik.control import runtime
from softarm_ik.data.dataset import from_simulation
from softarm_ik.learn.train import TrainConfig, load_networks, save, train

RSS_RUNTIME = """
import numpy as np, psutil
from softarm_ik.control import runtime
model = runtime.load({path!r})
session = runtime.ControllerSession(model)
session.prime(np.full(6, 80.0))
session.command(np.asarray(model.workspace["center_m"]))
print(psutil.Process().memory_info().rss)
"""

RSS_TORCH = """
import numpy as np, psutil, torch
from softarm_ik.learn.train import load_networks
forward, inverse, meta = load_networks({path!r})
with torch.no_grad():
    inverse(torch.zeros(1, 3), torch.zeros(1, 3, 3), torch.zeros(1, 3, 6))
print(psutil.Process().memory_info().rss)
"""


def percentiles(samples_s: list[float]) -> tuple[float, float]:
    """Median and 99th percentile, in microseconds."""
    values = np.asarray(samples_s) * 1e6
    return float(np.median(values)), float(np.percentile(values, 99))


def rss_mb(code: str) -> float:
    """RSS of a fresh Python process running ``code`` (which prints its RSS)."""
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    return int(result.stdout.strip().splitlines()[-1]) / 2**20


def main() -> None:
    frames = int(sys.argv[1]) if len(sys.argv) > 1 else 13_000
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 3000
    torch.set_num_threads(1)

    started = time.perf_counter()
    dataset = from_simulation(n_frames=frames, seed=0)
    simulate_s = time.perf_counter() - started
    config = TrainConfig(losses="f+c")
    trained = train([dataset], ["sim"], config, dataset.arm_config, log=lambda _: None)
    train_s = trained.metrics["train_seconds"]
    epochs = trained.metrics["epochs_run"]
    print(
        f"training, {frames} frames, f+c: {train_s:.1f} s for {epochs} epochs "
        f"({train_s / epochs:.2f} s/epoch, best epoch {trained.metrics['best_epoch']}, "
        f"validation F {trained.metrics['validation']['forward_mean_mm']:.1f} mm); "
        f"baseline simulating the campaign {simulate_s:.1f} s; ratio {train_s / simulate_s:.1f}x"
    )

    with tempfile.TemporaryDirectory() as tmp:
        path = save(trained, Path(tmp) / "model.npz")
        model = runtime.load(path)
        _, inverse, meta = load_networks(path)
        norm = meta["normalization_object"]
        session = runtime.ControllerSession(model)
        session.prime(np.full(6, 80.0))
        target = np.asarray(model.workspace["center_m"])
        numpy_s, torch_s = [], []
        t_in = torch.as_tensor(norm.p_to_z(target)[None], dtype=torch.float32)
        p_in = torch.as_tensor(norm.p_to_z(session.position_history_m)[None], dtype=torch.float32)
        u_in = torch.as_tensor(
            norm.u_to_z(session.pressure_history_kpa)[None], dtype=torch.float32
        )
        with torch.no_grad():
            for _ in range(steps):
                t0 = time.perf_counter()
                session.command(target)
                t1 = time.perf_counter()
                u_z = inverse(t_in, p_in, u_in)
                norm.u_from_z(u_z.numpy())
                t2 = time.perf_counter()
                numpy_s.append(t1 - t0)
                torch_s.append(t2 - t1)
        np_med, np_p99 = percentiles(numpy_s)
        th_med, th_p99 = percentiles(torch_s)
        print(
            f"inverse step latency over {steps} steps: numpy runtime median {np_med:.0f} us, "
            f"p99 {np_p99:.0f} us; torch median {th_med:.0f} us, p99 {th_p99:.0f} us; "
            f"ratio numpy/torch {np_med / th_med:.2f}x (median)"
        )
        runtime_mb = rss_mb(RSS_RUNTIME.format(path=str(path)))
        torch_mb = rss_mb(RSS_TORCH.format(path=str(path)))
        print(
            f"RSS of a fresh process: runtime only {runtime_mb:.0f} MB; with torch "
            f"{torch_mb:.0f} MB; ratio {runtime_mb / torch_mb:.2f}x"
        )


if __name__ == "__main__":
    main()
