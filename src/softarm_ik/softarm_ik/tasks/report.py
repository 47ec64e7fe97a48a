"""The task run's report, without ROS: each step's error in mm, and how the run ended."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from softarm_ik.tasks.machine import TaskRun


def summary_line(run: TaskRun) -> str:
    """How the run ended, in one line (the node logs it; the report opens with it)."""
    errors = [r.error_mm for r in run.results if not math.isnan(r.error_mm)]
    scored = (
        f"mean error {np.mean(errors):.1f} mm, max {np.max(errors):.1f} mm"
        if errors
        else ("no step measured")
    )
    done = sum(1 for r in run.results if r.periods >= r.step.dwell)
    if run.stop_request is not None and run.phase != "done":
        ended = f"stopped at step {run.index + 1}: {run.stop_request.reason}"
    else:
        ended = "done"
    return f"task {run.task.name} {ended}; {done}/{len(run.task.steps)} steps completed, {scored}"


def report_markdown(run: TaskRun, notes: list[str]) -> str:
    """The markdown report: the outcome, one row per step reached, the faults seen."""
    lines = [
        f"# Task {run.task.name}",
        "",
        f"Task file: `{run.task.source}`. {summary_line(run)}.",
        "",
        "| step | name | what | periods | target (mm) | measured (mm) | error (mm) | effector |",
        "|---:|---|---|---:|---|---|---:|---|",
    ]
    for result in run.results:
        step = result.step
        what = step.describe().split(": ", 1)[1]
        if result.projected:
            what += " (projected into the workspace)"
        error = "-" if math.isnan(result.error_mm) else f"{result.error_mm:.1f}"
        lines.append(
            f"| {result.index + 1} | {step.name} | {what} | {result.periods}/{step.dwell} | "
            f"{_mm(result.target_m)} | {_mm(result.measured_m)} | {error} | "
            f"{result.action_outcome or '-'} |"
        )
    if run.stop_request is not None:
        rule = "released" if run.stop_request.release_effector else "left as it was"
        lines += [
            "",
            f"Stopped: {run.stop_request.reason}. The effector was {rule} (rule "
            f"`on_stop: {run.task.on_stop}`), then the valves were vented.",
        ]
    if notes:
        lines += ["", "## Warnings and errors", ""] + [f"- {note}" for note in notes]
    return "\n".join(lines) + "\n"


def write_report(run: TaskRun, notes: list[str], path: str | Path) -> Path:
    """Write the report to ``path`` (folders created) and return it."""
    file = Path(path)
    file.parent.mkdir(parents=True, exist_ok=True)
    file.write_text(report_markdown(run, notes))
    return file


def _mm(point_m: np.ndarray | None) -> str:
    if point_m is None or not np.all(np.isfinite(point_m)):
        return "-"
    x, y, z = (float(v) * 1000.0 for v in point_m)
    return f"{x:.1f}, {y:.1f}, {z:.1f}"
