"""Offline trajectory tracking on the simulated arm (no ROS): ``softarm_evaluate``.

    softarm_evaluate models/arm.npz --trajectories circle star --plots out/

The model (or a baseline with the same interface) drives ``softarm_sim
.SimulatedArm`` through the same ``softarm_ik.control.controller.InverseController`` step the
``ik_controller`` node runs: each of the paper's planar paths is mapped into the
workspace covered by the training data (``softarm_ik.control.trajectories.Workspace``), a
few lead-in commands at the path's start are not scored, then one command per 3 s of
arm time. A step's error is the 3-D distance between its target and the mocap tip
position at the end of its period (a dropout is counted as missing), the rule
``softarm_ik.evaluation.scoring`` applies to bags; summaries are that module's too.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from softarm_common.cli import command_main
from softarm_ik.control import runtime
from softarm_ik.control.controller import InverseController
from softarm_ik.control.trajectories import (
    LEAD_IN_STEPS,
    TRAJECTORY_NAMES,
    Workspace,
    trajectory_targets,
)
from softarm_ik.evaluation.scoring import TrackingRun, plot_tracking, steps_cell
from softarm_sim import SimulatedArm, SimulatorConfig


def track_trajectory(
    model: Any,
    workspace: Workspace,
    arm_config: SimulatorConfig,
    trajectory: str,
    *,
    arm_seed: int = 0,
    n_steps: int = 40,
    fill: float = 0.6,
    lead_in: int = LEAD_IN_STEPS,
    closed_loop: bool = False,
    period_s: float = 3.0,
) -> TrackingRun:
    """Run one trajectory on a fresh simulated arm; return the scored steps."""
    _, targets = trajectory_targets(trajectory, workspace, n_steps, fill)
    arm = SimulatedArm(arm_config, seed=arm_seed)
    controller = InverseController(
        model, workspace, max_pressure_kpa=arm_config.max_pressure_kpa, closed_loop=closed_loop
    )
    plan = np.vstack([np.repeat(targets[:1], lead_in, axis=0), targets])
    measured: np.ndarray | None = None
    times, tips, commands, corrected = [], [], [], []
    for target in plan:
        step = controller.step(target, measured)
        times.append(arm.time_s)
        arm.step(step.pressure_kpa, period_s)
        sample = arm.mocap_sample()
        measured = sample.position_m[0].copy() if bool(sample.valid[0]) else None
        tips.append(np.full(3, np.nan) if measured is None else measured)
        commands.append(step.pressure_kpa)
        corrected.append(step.closed_loop)
    return TrackingRun(
        trajectory=trajectory,
        closed_loop=closed_loop,
        time_s=np.asarray(times[lead_in:]),
        target_m=targets,
        measured_m=np.asarray(tips[lead_in:]),
        pressure_kpa=np.asarray(commands[lead_in:]),
        corrected=np.asarray(corrected[lead_in:]),
    )


def summarize(runs: Sequence[TrackingRun]) -> dict[str, Any]:
    """Per-trajectory summaries and the overall one over all scored steps pooled."""
    errors = np.concatenate([run.errors_mm for run in runs])
    return {
        "trajectories": [run.summary() for run in runs],
        "overall": {
            "steps": int(sum(len(run.time_s) for run in runs)),
            "mode": "closed" if all(run.closed_loop for run in runs) else "open",
            "open_loop_steps": int(sum(run.open_loop_steps for run in runs)),
            "missing": int(sum(run.missing for run in runs)),
            "mean_mm": float(errors.mean()),
            "std_mm": float(errors.std()),
            "max_mm": float(errors.max()),
        },
    }


def evaluate(
    model: Any,
    workspace: Workspace,
    arm_config: SimulatorConfig,
    trajectories: Sequence[str] = TRAJECTORY_NAMES,
    **options: Any,
) -> list[TrackingRun]:
    """``track_trajectory`` each trajectory with the same options."""
    return [
        track_trajectory(model, workspace, arm_config, name, **options) for name in trajectories
    ]


def format_summary(summary: dict[str, Any]) -> str:
    """A markdown table of a summary: one row per trajectory, then overall."""
    lines = [
        "| trajectory | steps | mean (mm) | std (mm) | max (mm) |",
        "|---|---|---|---|---|",
    ]
    for row in [*summary["trajectories"], {"trajectory": "overall", **summary["overall"]}]:
        lines.append(
            f"| {row['trajectory']} | {steps_cell(row)} | {row['mean_mm']:.2f} | "
            f"{row['std_mm']:.2f} | {row['max_mm']:.2f} |"
        )
    return "\n".join(lines)


def campaign_arm_seed(meta: dict[str, Any]) -> int:
    """The simulated arm a model's training campaign ran on (its seed), else 0."""
    for source in meta.get("provenance", {}).get("datasets", []):
        collection = source.get("collection") or {}
        if "arm_seed" in collection and collection["arm_seed"] is not None:
            return int(collection["arm_seed"])
        if "seed" in collection:
            return int(collection["seed"])
    return 0


@command_main("softarm_evaluate")
def main(argv: Sequence[str] | None = None) -> int:
    """``softarm_evaluate``: track the paper's trajectories with a model on the simulator."""
    parser = argparse.ArgumentParser(prog="softarm_evaluate", description=__doc__.split("\n")[0])
    parser.add_argument("model", help="model file written by softarm_train")
    parser.add_argument("--trajectories", nargs="+", default=list(TRAJECTORY_NAMES))
    parser.add_argument("--steps", type=int, default=40, help="commands per trajectory")
    parser.add_argument("--fill", type=float, default=0.6, help="share of the workspace used")
    parser.add_argument("--lead-in", type=int, default=LEAD_IN_STEPS)
    parser.add_argument("--closed-loop", action="store_true", help="use the mocap feedback")
    parser.add_argument(
        "--arm", default="", help="simulator file or arm description (default: the packaged)"
    )
    parser.add_argument(
        "--arm-seed", type=int, help="simulated arm seed (default: the training campaign's)"
    )
    parser.add_argument("--json", help="write the summary as JSON here")
    parser.add_argument("--plots", help="directory for one Figure-4 style PNG per trajectory")
    args = parser.parse_args(argv)
    model = runtime.load(args.model)
    arm_config = SimulatorConfig.load(args.arm)
    seed = campaign_arm_seed(model.meta) if args.arm_seed is None else args.arm_seed
    model.check_arm(arm_config.record(seed))
    workspace = Workspace.from_dict(model.workspace)
    runs = evaluate(
        model,
        workspace,
        arm_config,
        args.trajectories,
        arm_seed=seed,
        n_steps=args.steps,
        fill=args.fill,
        lead_in=args.lead_in,
        closed_loop=args.closed_loop,
    )
    summary = summarize(runs)
    print(format_summary(summary))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1))
    if args.plots:
        for run in runs:
            path, _ = trajectory_targets(run.trajectory, workspace, args.steps, args.fill)
            plot_tracking(run, path, workspace, Path(args.plots) / f"{run.trajectory}.png")
    return 0
