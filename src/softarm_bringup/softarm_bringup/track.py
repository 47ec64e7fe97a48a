"""``softarm_track``: run trajectories through the real node set, then score them from the bags.

Each run starts the node set of a bringup configuration (by default
``sim_tracking.yaml``: recorder, fake hardware in lock-step, ik_controller) with the
model, the trajectory and the mode set, waits for the controller to finish the path,
stops the set, and scores the bag (``softarm_ik.evaluation.scoring``). The same command runs
the device path (``sim_devices_tracking.yaml``: valve bridge over Modbus and mocap
node over VRPN against the fake hardware's devices) and, with a configuration of
real addresses, the real arm.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from softarm_bringup.supervisor import Supervisor, load_config, print_to_stderr
from softarm_common.cli import command_main
from softarm_common.errors import SoftarmError
from softarm_ik.control import runtime
from softarm_ik.control.trajectories import TRAJECTORY_NAMES, Workspace, trajectory_targets
from softarm_ik.evaluation.scoring import TrackingRun, plot_tracking, read_tracking, steps_cell

MODES = {"open": False, "closed": True}


@dataclass(frozen=True)
class TrackingJob:
    """One run to make: which model, path and mode, on which node set, into which folder."""

    model: Path
    trajectory: str
    closed_loop: bool
    out_dir: Path
    config: Path = Path("sim_tracking.yaml")
    n_steps: int = 40
    seed: int = 0
    timeout_s: float = 600.0

    @property
    def name(self) -> str:
        """The run's bag name."""
        stem = Path(self.trajectory).stem
        return f"track_{stem}_{'closed' if self.closed_loop else 'open'}"


def run_job(job: TrackingJob, echo: Callable[[str], None] | None = None) -> TrackingRun:
    """Run one trajectory through ROS and return it scored; writes the bag and a PNG."""
    overrides: dict[str, dict[str, Any]] = {
        "recorder": {"output_dir": str(job.out_dir), "name": job.name},
        "ik_controller": {
            "model": str(job.model),
            "trajectory": job.trajectory,
            "closed_loop": job.closed_loop,
            "n_steps": job.n_steps,
        },
    }
    if any(spec.label == "fake_hardware" for spec in load_config(job.config)):
        overrides["fake_hardware"] = {"seed": job.seed}  # which simulated arm
    bag = job.out_dir / job.name
    if bag.exists():
        raise SoftarmError(f"bag {bag} exists already: choose another --out")
    specs = load_config(job.config, overrides)
    if Supervisor(specs, job.out_dir / "logs" / job.name, echo=echo).run(timeout_s=job.timeout_s):
        raise KeyboardInterrupt  # the run was interrupted: stop here, exit 130
    runs = [r for r in read_tracking(bag) if r.closed_loop == job.closed_loop]
    if len(runs) != 1:
        raise SoftarmError(f"{bag}: expected one {job.name} run, found {len(runs)}")
    model = runtime.load(job.model)
    workspace = Workspace.from_dict(model.workspace)
    planar, _ = trajectory_targets(job.trajectory, workspace, job.n_steps)
    plot_tracking(runs[0], planar, workspace, job.out_dir / f"{job.name}.png")
    return runs[0]


#: A table column: its header, its markdown alignment, and its cell of a summary.
Column = tuple[str, str, Callable[[dict[str, Any]], str]]


def _mm(key: str) -> Callable[[dict[str, Any]], str]:
    return lambda s: f"{s[key]:.1f}"


_RUN: tuple[Column, ...] = (
    ("trajectory", "---", lambda s: s["trajectory"]),
    ("mode", "---", lambda s: s["mode"]),
)
_RESULTS: tuple[Column, ...] = (
    *_RUN,
    ("steps", "---:", steps_cell),
    ("mean (mm)", "---:", _mm("mean_mm")),
    ("std (mm)", "---:", _mm("std_mm")),
    ("max (mm)", "---:", _mm("max_mm")),
)
_WORST: tuple[Column, ...] = (
    *_RUN,
    ("worst step", "---:", lambda s: f"{s['worst_step'] + 1} of {s['steps']}"),
    ("its error (mm)", "---:", _mm("max_mm")),
    ("first step's error (mm)", "---:", _mm("first_mm")),
)


def _table(columns: Sequence[Column], summaries: Sequence[dict[str, Any]]) -> str:
    lines = [
        "| " + " | ".join(header for header, _, _ in columns) + " |",
        "|" + "|".join(align for _, align, _ in columns) + "|",
    ]
    lines += ["| " + " | ".join(cell(s) for _, _, cell in columns) + " |" for s in summaries]
    return "\n".join(lines)


def results_table(summaries: Sequence[dict[str, Any]]) -> str:
    """A markdown table of tracking results, one row per run."""
    return _table(_RESULTS, summaries)


def worst_steps_table(summaries: Sequence[dict[str, Any]]) -> str:
    """Where each run's worst step is, beside its first scored step (is the lead-in enough?)."""
    return _table(_WORST, summaries)


@command_main("softarm_track")
def main(argv: Sequence[str] | None = None) -> int:
    """Run the softarm_track command line."""
    parser = argparse.ArgumentParser(prog="softarm_track", description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, required=True, help="model file (softarm_train)")
    parser.add_argument(
        "--trajectory",
        action="append",
        default=None,
        help=f"{', '.join(TRAJECTORY_NAMES)} or a path file (repeatable; default: all four)",
    )
    parser.add_argument("--mode", choices=["open", "closed", "both"], default="both")
    parser.add_argument("--out", type=Path, default=Path("out/tracking"), help="output folder")
    parser.add_argument("--config", default="sim_tracking.yaml", help="bringup configuration")
    parser.add_argument("--steps", type=int, default=40, help="commands per trajectory")
    parser.add_argument("--seed", type=int, default=0, help="simulated arm seed")
    parser.add_argument("--verbose", action="store_true", help="echo the nodes' output")
    args = parser.parse_args(list(argv) if argv is not None else sys.argv[1:])
    modes = list(MODES) if args.mode == "both" else [args.mode]
    summaries = []
    for trajectory in args.trajectory or TRAJECTORY_NAMES:
        for mode in modes:
            job = TrackingJob(
                args.model,
                trajectory,
                MODES[mode],
                args.out,
                Path(args.config),
                args.steps,
                args.seed,
            )
            print(f"softarm_track: {job.name} ...", flush=True)
            summary = run_job(job, print_to_stderr if args.verbose else None).summary()
            print(
                f"  mean {summary['mean_mm']:.1f} mm, std {summary['std_mm']:.1f} mm, "
                f"max {summary['max_mm']:.1f} mm",
                flush=True,
            )
            summaries.append(summary)
    print(results_table(summaries))
    (args.out / "results.json").write_text(json.dumps(summaries, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
