"""Scoring a tracking run from its bag, and drawing it like the paper's Figure 4.

A step is one ``controller_state`` (the target and the command, stamped when the
command went out at t_k). Its measured tip position is the last ``tip_pose`` stamped in
(t_k, t_k + period]: where the arm was at the end of the period the command had, the
same rule that makes training frames from bags. The step's error is the 3-D distance
between that position and the target; a step without a pose in its period is counted
as missing, not scored. Lead-in steps (the arm travelling from rest to the path's
start) are not scored.

A run is keyed by the mode the controller ran in (``ControllerState.mode``), not by
each step's ``closed_loop``: a closed-loop run whose mocap went stale for a few steps
is still one closed-loop run, and its summary says how many of its steps fell back to
open loop. Bags recorded before ``mode`` existed are read with the older message
definition, and each step's ``closed_loop`` stands for the mode.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from softarm_bag import BagError, SerdeError, read_messages, typestore, typestore_before
from softarm_ik.control.trajectories import LEAD_IN, Workspace
from softarm_ik.data.dataset import last_in_frames

STATE_TYPE = "softarm_msgs/msg/ControllerState"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"


@dataclass(frozen=True)
class TrackingRun:
    """The scored steps of one trajectory run (lead-in removed), in step order."""

    trajectory: str
    closed_loop: bool  #: the mode the controller ran in
    time_s: np.ndarray  #: (K,) command times
    target_m: np.ndarray  #: (K, 3)
    measured_m: np.ndarray  #: (K, 3), NaN where no pose fell in the step's period
    pressure_kpa: np.ndarray  #: (K, 6)
    #: (K,) whether a measurement corrected each step's command (None: as the mode says)
    corrected: np.ndarray | None = None

    @property
    def open_loop_steps(self) -> int:
        """Steps whose command was not corrected by a measurement (all, in open loop)."""
        if not self.closed_loop:
            return len(self.time_s)
        if self.corrected is None:
            return 0
        return int((~np.asarray(self.corrected, dtype=bool)).sum())

    @property
    def errors_mm(self) -> np.ndarray:
        """3-D tip error of each measured step, millimetres."""
        ok = np.isfinite(self.measured_m).all(axis=1)
        return np.linalg.norm(self.measured_m[ok] - self.target_m[ok], axis=1) * 1000.0

    @property
    def missing(self) -> int:
        """Steps whose period held no tip pose."""
        return int((~np.isfinite(self.measured_m).all(axis=1)).sum())

    def summary(self) -> dict[str, float | int | str]:
        """Mean, standard deviation and maximum error in mm, with counts."""
        errors = self.errors_mm
        if len(errors) == 0:
            raise BagError(f"{self.trajectory}: no step has a measured tip pose to score")
        measured = np.isfinite(self.measured_m).all(axis=1)
        worst = int(np.flatnonzero(measured)[int(np.argmax(errors))])
        return {
            "trajectory": self.trajectory,
            "mode": "closed" if self.closed_loop else "open",
            "steps": len(self.time_s),
            "worst_step": worst,
            "first_mm": float(errors[0]) if measured[0] else float("nan"),
            "open_loop_steps": self.open_loop_steps,
            "missing": self.missing,
            "mean_mm": float(errors.mean()),
            "std_mm": float(errors.std()),
            "max_mm": float(errors.max()),
        }


def write_steps_csv(runs: Sequence[TrackingRun], path: str | Path) -> Path:
    """Every scored step of ``runs`` as CSV: where a run's worst steps are, and why.

    One row per step: trajectory, mode, step (0 = the first after the lead-in), whether
    a measurement corrected its command, target and measured tip (mm) and the error
    (mm, empty when no pose fell in its period).
    """
    path = Path(path)
    with path.open("w", newline="") as stream:
        out = csv.writer(stream)
        out.writerow(
            ["trajectory", "mode", "step", "corrected"]
            + [f"{k}_{a}_mm" for k in ("target", "measured") for a in "xyz"]
            + ["error_mm"]
        )
        for run in runs:
            mode = "closed" if run.closed_loop else "open"
            corrected = (
                np.full(len(run.time_s), run.closed_loop)
                if run.corrected is None
                else np.asarray(run.corrected, dtype=bool)
            )
            for k, (target, measured) in enumerate(zip(run.target_m, run.measured_m, strict=True)):
                seen = bool(np.isfinite(measured).all())
                error = float(np.linalg.norm(measured - target)) * 1000.0 if seen else None
                out.writerow(
                    [run.trajectory, mode, k, int(corrected[k])]
                    + [f"{v * 1000.0:.2f}" for v in target]
                    + [f"{v * 1000.0:.2f}" if seen else "" for v in measured]
                    + ["" if error is None else f"{error:.2f}"]
                )
    return path


def steps_cell(summary: dict) -> str:
    """A summary's step count for a table: a closed-loop run says how many fell back."""
    fell_back = summary.get("open_loop_steps", 0) if summary.get("mode") == "closed" else 0
    return f"{summary['steps']} ({fell_back} open loop)" if fell_back else str(summary["steps"])


def read_tracking(bag: str | Path, period_s: float = 3.0) -> list[TrackingRun]:
    """Read every trajectory run in ``bag`` (a directory or ``.mcap``), one per name and mode."""
    store, legacy = typestore(STATE_TYPE, POSE_TYPE), None
    states, poses = [], []
    for message in read_messages(bag):
        if message.msgtype == STATE_TYPE:
            try:
                state = store.deserialize_cdr(message.data, STATE_TYPE)
            except SerdeError:  # shorter than today's message: recorded before ``mode``
                legacy = legacy or typestore_before(STATE_TYPE, "mode")
                state = legacy.deserialize_cdr(message.data, STATE_TYPE)
            states.append(state)
        elif message.msgtype == POSE_TYPE and message.topic.endswith("tip_pose"):
            msg = store.deserialize_cdr(message.data, POSE_TYPE)
            p = msg.pose.position
            poses.append((_ns(msg.header.stamp), p.x, p.y, p.z))
    if not states:
        raise BagError(f"{bag}: no {STATE_TYPE} messages: not a tracking run")
    pose_array = np.array(sorted(poses)) if poses else np.empty((0, 4))
    runs = []
    keys = sorted({(s.trajectory, _closed_mode(s)) for s in states if s.trajectory != LEAD_IN})
    for name, closed in keys:
        steps = sorted(
            (s for s in states if (s.trajectory, _closed_mode(s)) == (name, closed)),
            key=lambda s: s.step,
        )
        step_ns = np.array([_ns(s.header.stamp) for s in steps])
        measured = last_in_frames(
            pose_array[:, 0].astype(np.int64),
            pose_array[:, 1:],
            step_ns,
            step_ns + round(period_s * 1e9),
        )
        runs.append(
            TrackingRun(
                trajectory=name,
                closed_loop=closed,
                time_s=step_ns / 1e9,
                target_m=np.array([[s.target.x, s.target.y, s.target.z] for s in steps]),
                measured_m=measured,
                pressure_kpa=np.array([list(s.pressure_kpa) for s in steps]),
                corrected=np.array([bool(s.closed_loop) for s in steps]),
            )
        )
    return runs


def _closed_mode(state: object) -> bool:
    """Whether the controller that sent ``state`` ran closed loop (older bags: the step)."""
    mode = getattr(state, "mode", "")
    if mode not in ("", "open", "closed"):
        raise BagError(f"controller_state step {state.step}: unknown mode {mode!r}")
    return mode == "closed" if mode else bool(state.closed_loop)


def plot_tracking(
    run: TrackingRun, planar_path: np.ndarray, workspace: Workspace, path: str | Path
) -> Path:
    """Write a PNG like the paper's Figure 4: planar path, mapped path, measured path.

    The mapped and measured paths are drawn in the workspace sheet's (u, v) axes, mm.
    """
    import matplotlib  # noqa: PLC0415 (plotting only where asked)

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt  # noqa: PLC0415

    def sheet(points: np.ndarray) -> np.ndarray:
        return (points - workspace.center_m) @ workspace.axes[:2].T * 1000.0

    figure, (left, right) = plt.subplots(1, 2, figsize=(9, 4.2))
    closed = (
        np.vstack([planar_path, planar_path[:1]]) if run.trajectory != "u_shape" else planar_path
    )
    left.plot(closed[:, 0], closed[:, 1], "r-", lw=1.5, label="planar path")
    left.set_title(f"{run.trajectory}: planar path")
    mapped, measured = sheet(run.target_m), sheet(run.measured_m)
    right.plot(mapped[:, 0], mapped[:, 1], "g.-", lw=1.2, label="mapped (target)")
    right.plot(measured[:, 0], measured[:, 1], "b.-", lw=1.2, label="measured")
    stats = run.summary()
    right.set_title(
        f"{'closed' if run.closed_loop else 'open'} loop: mean {stats['mean_mm']:.1f} mm, "
        f"max {stats['max_mm']:.1f} mm"
    )
    right.set_xlabel("u (mm)")
    right.set_ylabel("v (mm)")
    for axes in (left, right):
        axes.set_aspect("equal", adjustable="datalim")
        axes.grid(alpha=0.3)
        axes.legend(loc="best", fontsize=8)
    figure.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=110)
    plt.close(figure)
    return out


def _ns(stamp: object) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)  # type: ignore[attr-defined]
