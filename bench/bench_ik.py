"""Dual LSTM costs: training time, per-step inverse latency, and the runtime's memory.

1. Training: ``softarm_train``'s loop on a 13,000-frame simulated campaign (the paper's
   size), loss set f+c, default epochs and early stopping, one thread. Baseline in the
   same run: simulating that campaign (``from_simulation``).
2. Latency of one inverse step (G for one target, from a 3-step history): the numpy
   runtime (``ControllerSession.command``) beside torch (``InverseModel`` under ``no_grad``, one
   thread, float32, eager), same model, same inputs; median and 99th percentile.
3. Latency of F on the 12 probes of one numeric Jacobian (``ControllerSession.jacobian``)
   beside torch's ``ForwardModel`` on the same 12 windows, and of one whole closed-loop
   step (``InverseController.step``: G, then 5 damped Gauss-Newton iterations, each an
   F Jacobian and an F prediction) beside the same controller driving the torch
   networks (``TorchModel``).
4. Resident memory (RSS) of a fresh process that loads the model with the runtime and
   runs a step, beside one that also imports torch and loads the torch networks.

Usage: ``python bench/bench_ik.py [frames] [latency_steps]`` (defaults 13000, 3000).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from softarm_ik.control import runtime
from softarm_ik.control.controller import InverseController
from softarm_ik.control.modelfile import Normalization
from softarm_ik.control.span import PressureSpan
from softarm_ik.control.trajectories import Workspace
from softarm_ik.data.dataset import from_simulation
from softarm_ik.learn.models import ForwardModel, InverseModel
from softarm_ik.learn.train import TrainConfig, load_networks, save, train

#: Calls timed back to back before switching between numpy and torch: both run warm
#: (one call of the other in between evicts what a call had in cache), and both see
#: the same machine, the blocks alternating through the run.
BLOCK = 100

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


class TorchModel:
    """The torch networks (float32, eager, ``no_grad``) behind ``DualModel``'s interface.

    What ``InverseController`` needs (``window``, ``forward``, ``inverse``, ``jacobian``,
    ``pressure_span``), so the closed-loop step can be timed on torch as the same-run
    baseline.
    """

    def __init__(
        self,
        forward: ForwardModel,
        inverse: InverseModel,
        norm: Normalization,
        ceiling: float,
        radii_kpa: np.ndarray,
        *,
        pressure_span: PressureSpan | None,
    ) -> None:
        self.window = forward.window
        self.play_radii_kpa = radii_kpa
        self.pressure_span = pressure_span
        self._forward, self._inverse, self._norm, self._ceiling = forward, inverse, norm, ceiling

    def forward(
        self, pressure_window_kpa: np.ndarray, play_kpa: np.ndarray | None = None
    ) -> np.ndarray:
        """Tip positions (m) of pressure windows (kPa), batched or single."""
        u = np.asarray(pressure_window_kpa, dtype=float)
        batch = u.reshape(-1, self.window + 1, 6)
        play = None
        if play_kpa is not None:
            play_z = self._norm.play_to_z(play_kpa)
            play_z = np.broadcast_to(play_z, (len(batch), *play_z.shape[-2:]))
            play = torch.as_tensor(np.array(play_z), dtype=torch.float32)
        with torch.no_grad():
            p_z = self._forward(
                torch.as_tensor(self._norm.u_to_z(batch), dtype=torch.float32), play
            )
        p = self._norm.p_from_z(p_z.numpy().astype(float))
        return p[0] if u.ndim == 2 else p

    def inverse(self, target: np.ndarray, u_hist: np.ndarray, p_hist: np.ndarray) -> np.ndarray:
        """Pressures (kPa) for one target from the histories, clipped like the runtime's."""
        norm, as_tensor = self._norm, torch.as_tensor
        with torch.no_grad():
            u_z = self._inverse(
                as_tensor(norm.p_to_z(target)[None], dtype=torch.float32),
                as_tensor(norm.p_to_z(p_hist)[None], dtype=torch.float32),
                as_tensor(norm.u_to_z(u_hist)[None], dtype=torch.float32),
            )
        return np.clip(norm.u_from_z(u_z.numpy()[0].astype(float)), 0.0, self._ceiling)

    def jacobian(
        self, pressure_window_kpa: np.ndarray, play_kpa: np.ndarray | None = None
    ) -> np.ndarray:
        """F's Jacobian by the runtime's central differences (12 probes, one batch)."""
        return runtime.numeric_jacobian(
            lambda probes: self.forward(probes, play_kpa), pressure_window_kpa
        )


def timed(function: Callable[[], object], repeats: int) -> list[float]:
    """Seconds each of ``repeats`` calls of ``function()`` took."""
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        samples.append(time.perf_counter() - start)
    return samples


def report(what: str, numpy_s: list[float], torch_s: list[float]) -> None:
    """Print median and p99 of both and how many times faster numpy is (medians)."""
    np_med, np_p99 = percentiles(numpy_s)
    th_med, th_p99 = percentiles(torch_s)
    print(
        f"{what} over {len(numpy_s)} calls: numpy runtime median {np_med:.0f} us, "
        f"p99 {np_p99:.0f} us; torch median {th_med:.0f} us, p99 {th_p99:.0f} us; "
        f"numpy {th_med / np_med:.1f}x faster (medians)"
    )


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
        forward, inverse, meta = load_networks(path)
        norm = meta["normalization_object"]
        session = runtime.ControllerSession(model)
        session.prime(np.full(6, 80.0))
        target = np.asarray(model.workspace["center_m"])
        t_in = torch.as_tensor(norm.p_to_z(target)[None], dtype=torch.float32)
        p_in = torch.as_tensor(norm.p_to_z(session.position_history_m)[None], dtype=torch.float32)
        u_in = torch.as_tensor(
            norm.u_to_z(session.pressure_history_kpa)[None], dtype=torch.float32
        )
        numpy_s, torch_s = [], []
        with torch.no_grad():
            for _ in range(steps // BLOCK):
                numpy_s += timed(lambda: session.command(target), BLOCK)
                torch_s += timed(lambda: norm.u_from_z(inverse(t_in, p_in, u_in).numpy()), BLOCK)
        report("inverse step (G alone)", numpy_s, torch_s)

        torch_model = TorchModel(
            forward,
            inverse,
            norm,
            model.max_pressure_kpa,
            model.play_radii_kpa,
            pressure_span=model.pressure_span,
        )
        torch_session = runtime.ControllerSession(torch_model)
        torch_session.prime(np.full(6, 80.0))
        command = session.command(target)
        numpy_s, torch_s = [], []
        for _ in range(steps // 3 // BLOCK):
            numpy_s += timed(lambda: session.jacobian(command), BLOCK)
            torch_s += timed(lambda: torch_session.jacobian(command), BLOCK)
        report("F on the 12 probes of a Jacobian", numpy_s, torch_s)

        workspace = Workspace.from_dict(model.workspace)
        controllers = [
            InverseController(m, workspace, closed_loop=True) for m in (model, torch_model)
        ]
        measured = target + 0.002
        for controller in controllers:
            controller.step(target)
        numpy_s, torch_s = [], []
        for _ in range(steps // 10 // 10):
            numpy_s += timed(lambda: controllers[0].step(target, measured), 10)
            torch_s += timed(lambda: controllers[1].step(target, measured), 10)
        report("closed-loop step (G + 5 Gauss-Newton iterations)", numpy_s, torch_s)
        runtime_mb = rss_mb(RSS_RUNTIME.format(path=str(path)))
        torch_mb = rss_mb(RSS_TORCH.format(path=str(path)))
        print(
            f"RSS of a fresh process: runtime only {runtime_mb:.0f} MB; with torch "
            f"{torch_mb:.0f} MB; ratio {runtime_mb / torch_mb:.2f}x"
        )


if __name__ == "__main__":
    main()
