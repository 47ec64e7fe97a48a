"""``make demo``: the paper's pipeline end to end on the simulated arm, through ROS.

1. a data collection campaign (collector, fake hardware in lock-step, recorder) into
   a rosbag2 MCAP bag, in simulated time;
2. the bag into a training dataset;
3. the forward and inverse LSTMs trained with the paper's f+c loss;
4. the four trajectories tracked through the real node set, open loop (the paper's
   mode) and closed loop, each scored from its bag;
5. pick-and-place trials through the task node, each on another simulated arm
   instance, scored by where the object ended;
6. a results table beside the paper's numbers and a markdown report with the PNGs.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from softarm_bringup.supervisor import Supervisor, load_config
from softarm_bringup.track import TrackingJob, results_table, run_job, worst_steps_table
from softarm_bringup.trials import TaskTrial, TrialResult, run_trial, trials_table
from softarm_common.cli import command_main
from softarm_common.errors import SoftarmError
from softarm_ik.control.trajectories import TRAJECTORY_NAMES
from softarm_ik.data.dataset import from_bags
from softarm_ik.evaluation.scoring import write_steps_csv
from softarm_ik.learn import train
from softarm_ik.tasks.taskfile import find_task, packaged_tasks
from softarm_sim import SimulatorConfig

#: The paper's trajectory tracking result (section III.A) and Table I's f+c column, mm.
PAPER = {"tracking": (31.43, 13.85, 65.86), "table_f+c": (30.47, 14.42, 62.25)}


class Stages:
    """Prints each stage with its elapsed time, and keeps the times for the report."""

    def __init__(self) -> None:
        self.started = time.monotonic()
        self.times: dict[str, float] = {}
        self._name = ""
        self._t0 = 0.0

    def begin(self, name: str) -> None:
        """Start timing stage ``name``."""
        self._name, self._t0 = name, time.monotonic()
        print(f"\n== {name}", flush=True)

    def end(self, note: str = "") -> None:
        """Close the current stage."""
        self.times[self._name] = time.monotonic() - self._t0
        print(f"   {note + '; ' if note else ''}{self.times[self._name]:.1f} s", flush=True)


def show_progress(line: str) -> None:
    """Echo what a person wants to see while the nodes run: progress and trouble."""
    if "[collector]" in line or "WARN" in line or "ERROR" in line:
        print("   " + line, flush=True)


@command_main("softarm_demo")
def main(argv: Sequence[str] | None = None) -> int:
    """Run the demo."""
    parser = argparse.ArgumentParser(prog="softarm_demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=13000, help="campaign frames (as the paper)")
    parser.add_argument("--epochs", type=int, default=30, help="training epochs (upper bound)")
    parser.add_argument("--steps", type=int, default=40, help="commands per trajectory")
    parser.add_argument("--seed", type=int, default=0, help="seed of the arm, campaign, training")
    parser.add_argument("--trials", type=int, default=10, help="pick-and-place trials")
    parser.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    args = parser.parse_args(list(argv) if argv is not None else sys.argv[1:])
    torch.set_num_threads(1)
    out = args.out / time.strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True)
    stages = Stages()
    stages.begin(f"1/6 data collection: {args.frames} frames, one every 3 s of sim time")
    overrides = {
        "recorder": {"output_dir": str(out), "name": "campaign"},
        "fake_hardware": {"seed": args.seed},
        "collector": {"n_frames": args.frames, "seed": args.seed},
    }
    specs = load_config("sim_campaign", overrides)
    if Supervisor(specs, out / "logs" / "campaign", echo=show_progress).run():
        raise KeyboardInterrupt  # the run was interrupted: stop here, exit 130
    stages.end(f"bag {out / 'campaign'}")

    stages.begin("2/6 bag to dataset")
    dataset = from_bags([out / "campaign"])
    if int(dataset.valid.sum()) < args.frames:
        raise SoftarmError(
            f"the campaign in {out / 'campaign'} has {int(dataset.valid.sum())} valid frames "
            f"of {args.frames}: see {out / 'logs' / 'campaign'}"
        )
    dataset.save(out / "dataset.npz")
    print(dataset.summary(), flush=True)
    stages.end(f"{len(dataset)} frames")

    stages.begin("3/6 training F and G with L = L_forward + lambda L_consistency (f+c)")
    config = train.TrainConfig(losses="f+c", epochs=args.epochs, seed=args.seed)
    trained = train.train(
        [dataset], ["campaign"], config, dataset.arm_config, log=lambda m: print("   " + m)
    )
    model = train.save(trained, out / "model.npz")
    train.plot_history(trained.history, out / "training.png", "f+c training")
    stages.end(f"model {model}")

    stages.begin("4/6 tracking the four trajectories through ROS, open and closed loop")
    runs, summaries = [], []
    for trajectory in TRAJECTORY_NAMES:
        for closed in (False, True):
            job = TrackingJob(
                model, trajectory, closed, out, n_steps=args.steps, seed=args.seed + 1
            )
            runs.append(run_job(job, echo=show_progress))
            summary = runs[-1].summary()
            summaries.append(summary)
            print(
                f"   {job.name}: mean {summary['mean_mm']:.1f} mm, max {summary['max_mm']:.1f} mm",
                flush=True,
            )
    write_steps_csv(runs, out / "steps.csv")
    stages.end(f"every step in {out / 'steps.csv'}")

    stages.begin(f"5/6 pick and place: {args.trials} trials, arm seeds {args.seed + 1} on")
    task = find_task("pick_and_place", packaged_tasks())
    trials = []
    for k in range(args.trials):
        trial = TaskTrial(model, task, out, seed=args.seed + 1 + k)
        result = run_trial(trial, echo=show_progress)
        trials.append(result)
        print(
            f"   {trial.name}: object {result.error_m * 1e3:.1f} mm from the place point"
            + ("" if result.finished else f"; task stopped: {result.failure}"),
            flush=True,
        )
    placed = sum(r.succeeded() for r in trials)
    stages.end(f"{placed} of {len(trials)} placed within 15 mm")

    stages.begin("6/6 results")
    report = write_report(out, args, summaries, trained.metrics, stages, trials=trials)
    print(
        f"trained on simulated arm seed {args.seed}, tracked on simulated arm seed "
        f"{args.seed + 1} (same design, another instance)"
    )
    print(results_table(summaries + overall(summaries)))
    print("\n" + trials_table(trials))
    print(
        f"\npaper (open loop, four trajectories): mean {PAPER['tracking'][0]} mm, "
        f"std {PAPER['tracking'][1]} mm, max {PAPER['tracking'][2]} mm"
    )
    stages.end(f"report {report}")
    print(f"\ndemo finished in {time.monotonic() - stages.started:.0f} s; everything is in {out}")
    return 0


def overall(summaries: Sequence[dict]) -> list[dict]:
    """One row per mode over every scored step of all trajectories pooled.

    The pooled mean and standard deviation are those of all scored errors together,
    computed exactly from each run's count, mean and (population) standard deviation.
    """
    rows = []
    for mode in ("open", "closed"):
        mine = [s for s in summaries if s["mode"] == mode]
        scored = [s["steps"] - s["missing"] for s in mine]
        total = sum(scored)
        mean = sum(n * s["mean_mm"] for n, s in zip(scored, mine, strict=True)) / total
        square = sum(
            n * (s["std_mm"] ** 2 + s["mean_mm"] ** 2) for n, s in zip(scored, mine, strict=True)
        )
        rows.append(
            {
                "trajectory": "**all four**",
                "mode": mode,
                "steps": sum(s["steps"] for s in mine),
                "open_loop_steps": sum(s.get("open_loop_steps", 0) for s in mine),
                "mean_mm": mean,
                "std_mm": math.sqrt(max(square / total - mean**2, 0.0)),
                "max_mm": max(s["max_mm"] for s in mine),
            }
        )
    return rows


def write_report(
    out: Path,
    args: argparse.Namespace,
    summaries: list[dict],
    metrics: dict,
    stages: Stages,
    *,
    trials: Sequence[TrialResult],
) -> Path:
    """The markdown report: what ran, the table beside the paper, the figures."""
    mean, std, peak = PAPER["tracking"]
    simulated = SimulatorConfig.default()
    trained_on, tracked_on = simulated.fingerprint(args.seed), simulated.fingerprint(args.seed + 1)
    lines = [
        "# softarm demo report",
        "",
        f"Trained on the campaign of simulated arm seed {args.seed} (fingerprint "
        f"{trained_on}); tracked on simulated arm seed {args.seed + 1} (fingerprint "
        f"{tracked_on}), another instance of the same design (its actuator gains and noise "
        f"differ), not the one trained on. "
        f"Campaign of {args.frames} frames (the paper: 13,000) recorded through ROS in "
        f"lock-step simulated time; F and G trained with f+c; {args.steps} commands per "
        f"trajectory, one every 3 s. The 'all four' rows pool every scored step.",
        "",
        "## Tracking error",
        "",
        results_table(summaries + overall(summaries)),
        "",
        f"The paper, open loop over the same four trajectories: mean {mean} mm, std {std} mm,"
        f" max {peak} mm (Table I, f+c: {' / '.join(map(str, PAPER['table_f+c']))}).",
        "",
        "Where each run's worst step is (step 1 is the first after the lead-in; every "
        "step's target, tip and error: steps.csv):",
        "",
        worst_steps_table(summaries),
        "",
        "## Pick and place",
        "",
        f"The packaged pick_and_place task (softarm_ik/config/tasks) through task_node and "
        f"ik_controller (closed loop), with a suction cup and an object at the pick point, "
        f"each trial on another simulated arm instance (seeds {args.seed + 1} to "
        f"{args.seed + len(trials)}), none the one trained on. The object's end position "
        f"is the bag's last object_pose; each trial's task report (tasks/<trial>/) gives "
        f"every step's error.",
        "",
        trials_table(trials),
        "",
        *[f"![{r.name}]({r.name}.png)" for r in trials[:1] if r.object_m is not None],
        "",
        "## Training",
        "",
        "![training curves](training.png)",
        "",
        "```",
        json.dumps(metrics, indent=2, default=str),
        "```",
        "",
        "## Trajectories",
        "",
    ]
    for s in summaries:
        name = f"track_{s['trajectory']}_{s['mode']}"
        lines += [f"### {s['trajectory']}, {s['mode']} loop", "", f"![{name}]({name}.png)", ""]
    lines += ["## Stage times", ""] + [f"- {k}: {v:.1f} s" for k, v in stages.times.items()]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    (out / "results.json").write_text(json.dumps(summaries, indent=2))
    return path


if __name__ == "__main__":
    sys.exit(main())
