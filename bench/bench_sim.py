"""Simulator throughput: arm-steps per second at batch 1 and batch 1024.

One arm-step is one arm advanced by one 3-s campaign frame (60 internal substeps
of valve lag, hysteresis and creep), then its tip pose and one mocap sample. The
baseline, measured in the same run on the same batch, is a bare numpy
constant-curvature evaluation of a two-segment tip position (no actuator model, no
sensors): the least any simulator of this arm must do per step.

Usage: ``python bench/bench_sim.py [--quick]``.
"""

from __future__ import annotations

import itertools
import sys
import time
from collections.abc import Callable

import numpy as np

from softarm_sim import SimulatedArm, SimulatorConfig

FRAME_S = 3.0
CAMPAIGN_FRAMES = 13_000


def bare_tip(curvature: np.ndarray, length: float) -> np.ndarray:
    """Two-segment constant-curvature tip position, written out with plain numpy."""
    kx, ky = curvature[:, 0, 0], curvature[:, 0, 1]
    k = np.hypot(kx, ky) + 1e-12
    phi = np.arctan2(ky, kx)
    a = k * length
    p1 = np.stack(
        (np.cos(phi) * (1 - np.cos(a)) / k, np.sin(phi) * (1 - np.cos(a)) / k, np.sin(a) / k), 1
    )
    # Segment 1's tip rotation: about (-sin phi, cos phi, 0) by a (Rodrigues).
    axis = np.stack((-np.sin(phi), np.cos(phi), np.zeros_like(phi)), 1)
    k2x, k2y = curvature[:, 1, 0], curvature[:, 1, 1]
    k2 = np.hypot(k2x, k2y) + 1e-12
    phi2 = np.arctan2(k2y, k2x)
    a2 = k2 * length
    p2 = np.stack(
        (
            np.cos(phi2) * (1 - np.cos(a2)) / k2,
            np.sin(phi2) * (1 - np.cos(a2)) / k2,
            np.sin(a2) / k2,
        ),
        1,
    )
    cross = np.cross(axis, p2)
    dot = np.sum(axis * p2, 1, keepdims=True)
    rotated = (
        p2 * np.cos(a)[:, None]
        + cross * np.sin(a)[:, None]
        + axis * dot * (1 - np.cos(a))[:, None]
    )
    return p1 + rotated


def frames_of(arm: SimulatedArm, commands: np.ndarray) -> Callable[[], None]:
    """One arm-step per call: the next command for a frame, then a mocap sample."""
    cycle = itertools.cycle(commands)

    def step() -> None:
        arm.step(next(cycle), FRAME_S)
        arm.mocap_sample()

    return step


def rate(function: Callable[[], object], min_seconds: float) -> float:
    """Calls per second of ``function`` over at least ``min_seconds``."""
    function()
    calls, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < min_seconds:
        function()
        calls += 1
    return calls / elapsed


def main(argv: list[str]) -> int:
    """Print arm-steps per second beside the bare baseline, and the campaign time."""
    quick = "--quick" in argv
    seconds = 0.5 if quick else 2.0
    config = SimulatorConfig.default()
    rng = np.random.default_rng(0)
    print(f"{'batch':>6} {'sim arm-steps/s':>16} {'bare CC tips/s':>15} {'ratio':>7}")
    for batch in (1, 1024):
        arm = SimulatedArm(config, seed=0, batch=batch)
        commands = rng.uniform(0, 250, (64, batch, 6))
        sim_step = frames_of(arm, commands)

        curvature = rng.uniform(-5, 5, (batch, 2, 2))
        sim = rate(sim_step, seconds) * batch
        bare = (
            rate(lambda c=curvature: bare_tip(c, config.arm.segment_lengths_m[0]), seconds) * batch
        )
        print(f"{batch:>6} {sim:>16,.0f} {bare:>15,.0f} {sim / bare:>7.3f}")
    frames = 1300 if quick else CAMPAIGN_FRAMES
    arm = SimulatedArm(config, seed=0)
    commands = rng.uniform(0, 250, (frames, 6))
    start = time.perf_counter()
    for command in commands:
        arm.step(command, FRAME_S)
        arm.mocap_sample()
    elapsed = time.perf_counter() - start
    print(
        f"{frames} frames of {FRAME_S:g} s ({frames * FRAME_S / 3600:.1f} h of arm time), "
        f"batch 1: {elapsed:.2f} s wall, {frames * FRAME_S / elapsed:,.0f}x real time"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
