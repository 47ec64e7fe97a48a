"""Pick-and-place trials: a task run through the real node set on simulated arms, scored.

Each trial starts ``sim_task.yaml`` (recorder, fake hardware in lock-step with a
suction cup and an object lying at the task's pick point, ik_controller, task_node)
on one simulated arm instance (``seed``), waits for the task node to finish, and
reads from the bag where the object ended (the last ``object_pose``). A trial
succeeds when the task ran to its end and the object lies within ``tolerance_m`` of
the task's place point. The task node's own report (each step's error) is linked.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from softarm_bag import BagError, read_messages, typestore
from softarm_bringup.supervisor import NodeFailedError, Supervisor, load_config
from softarm_common.errors import ConfigError, SoftarmError
from softarm_ik.tasks.taskfile import Task, load_task

POSE_TYPE = "geometry_msgs/msg/PoseStamped"
#: The issue's bar: the object within 15 mm of the place point.
TOLERANCE_M = 0.015


@dataclass(frozen=True)
class TaskTrial:
    """One pick-and-place run to make: which model, task, arm instance, output folder."""

    model: Path
    task: Path
    out_dir: Path
    seed: int
    config: str = "sim_task.yaml"
    timeout_s: float = 600.0

    @property
    def name(self) -> str:
        """The trial's bag name."""
        return f"task_{self.task.stem}_seed{self.seed}"


@dataclass(frozen=True)
class TrialResult:
    """What one trial did: where the object ended, and whether the task finished."""

    name: str
    seed: int
    finished: bool
    object_m: np.ndarray | None
    place_m: np.ndarray
    report: Path | None
    failure: str = ""

    @property
    def error_m(self) -> float:
        """The object's distance from the place point (inf when it was never seen)."""
        if self.object_m is None:
            return float("inf")
        return float(np.linalg.norm(self.object_m - self.place_m))

    def succeeded(self, tolerance_m: float = TOLERANCE_M) -> bool:
        """The task finished and the object lies within ``tolerance_m`` of the place point."""
        return self.finished and self.error_m <= tolerance_m


def pick_and_place_points(task: Task) -> tuple[np.ndarray, np.ndarray]:
    """The task's pick (first ``grip``) and place (first ``release`` after it) targets."""
    grips = [s for s in task.steps if s.action == "grip" and s.target_m is not None]
    if not grips:
        raise ConfigError(f"task {task.name}: no grip step with a fixed target to pick at")
    after = task.steps[task.steps.index(grips[0]) :]
    releases = [s for s in after if s.action == "release" and s.target_m is not None]
    if not releases:
        raise ConfigError(f"task {task.name}: no release step with a fixed target after the grip")
    return np.array(grips[0].target_m), np.array(releases[0].target_m)


def positions(bag: Path, topic_end: str) -> np.ndarray:
    """The positions (n, 3) of the PoseStamped topic ending in ``topic_end``, in bag order."""
    store = typestore(POSE_TYPE)
    found = []
    for message in read_messages(bag):
        if message.topic.endswith(topic_end):
            p = store.deserialize_cdr(message.data, POSE_TYPE).pose.position
            found.append((p.x, p.y, p.z))
    return np.array(found).reshape(-1, 3)


def last_object_position(bag: Path) -> np.ndarray | None:
    """The object's last position in ``bag`` (``object_pose``), or None if it has none."""
    found = positions(bag, "/object_pose")
    return found[-1] if len(found) else None


def plot_trial(bag: Path, pick_m: np.ndarray, place_m: np.ndarray, path: Path) -> Path:
    """A PNG of one trial from above: the tip's path, the object's, pick and place points."""
    import matplotlib  # noqa: PLC0415 (plotting only where asked)

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt  # noqa: PLC0415

    tip, carried = positions(bag, "/tip_pose") * 1e3, positions(bag, "/object_pose") * 1e3
    figure, axis = plt.subplots(figsize=(5.5, 4.5))
    axis.plot(tip[:, 0], tip[:, 1], "-", color="0.6", lw=1, label="tip (mocap)")
    axis.plot(carried[:, 0], carried[:, 1], ".-", color="tab:blue", ms=4, label="object")
    axis.plot(*pick_m[:2] * 1e3, "g^", ms=10, label="pick point")
    axis.plot(*place_m[:2] * 1e3, "rv", ms=10, label="place point")
    axis.add_patch(
        plt.Circle(place_m[:2] * 1e3, TOLERANCE_M * 1e3, color="r", fill=False, ls="--")
    )
    axis.set(xlabel="x in softarm_base (mm)", ylabel="y (mm)", title=bag.name, aspect="equal")
    axis.legend(loc="best", fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path


def run_trial(trial: TaskTrial, echo: Callable[[str], None] | None = None) -> TrialResult:
    """Run one trial through ROS and score it from its bag."""
    task = load_task(trial.task)
    pick, place = pick_and_place_points(task)
    bag = trial.out_dir / trial.name
    if bag.exists():
        raise SoftarmError(f"bag {bag} exists already: choose another --out")
    reports = trial.out_dir / "tasks" / trial.name
    overrides: dict[str, dict[str, Any]] = {
        "recorder": {"output_dir": str(trial.out_dir), "name": trial.name},
        "fake_hardware": {
            "seed": trial.seed,
            "effector_kind": "suction",
            "object_present": True,
            "object_position_m": pick.tolist(),
        },
        "ik_controller": {"model": str(trial.model)},
        "task_node": {
            "model": str(trial.model),
            "task": str(trial.task),
            "report_dir": str(reports),
        },
    }
    specs = load_config(trial.config, overrides)
    failure = ""
    try:
        if Supervisor(specs, trial.out_dir / "logs" / trial.name, echo=echo).run(
            timeout_s=trial.timeout_s
        ):
            raise KeyboardInterrupt  # the trial was interrupted: no result, exit 130
    except NodeFailedError as error:
        failure = str(error)
    try:
        position = last_object_position(bag)
    except BagError as error:
        position, failure = None, failure or str(error)
    if position is not None:
        plot_trial(bag, pick, place, trial.out_dir / f"{trial.name}.png")
    written = sorted(reports.glob("*.md")) if reports.is_dir() else []
    return TrialResult(
        trial.name,
        trial.seed,
        not failure,
        position,
        place,
        written[-1] if written else None,
        failure,
    )


def trials_table(results: Sequence[TrialResult], tolerance_m: float = TOLERANCE_M) -> str:
    """A markdown table of the trials and the count that succeeded."""
    lines = [
        "| arm seed | task finished | object from place point, mm | within "
        f"{tolerance_m * 1e3:.0f} mm | task report |",
        "|---|---|---|---|---|",
    ]
    for r in results:
        error = "not seen" if r.object_m is None else f"{r.error_m * 1e3:.1f}"
        report = r.report.name if r.report else "none"
        finished = "yes" if r.finished else f"no ({r.failure})"
        mark = "yes" if r.succeeded(tolerance_m) else "no"
        lines.append(f"| {r.seed} | {finished} | {error} | {mark} | {report} |")
    good = sum(r.succeeded(tolerance_m) for r in results)
    lines.append(f"\n{good} of {len(results)} trials placed the object within tolerance.")
    return "\n".join(lines)
