"""The inverse controller's run, without ROS: when each step goes out and what it uses.

``ControlLoop`` is what the ``ik_controller`` node runs. It owns the periodic
schedule (one command per period on the node's clock, ``softarm_common.periodic``),
the ``Plan`` (what each step aims at), the latest measured tip pose and the
``InverseController``. On each look at the clock it says whether a step is due and,
if so, runs it and returns everything the node publishes and logs.

Pose freshness: a tip pose received more than ``stale_s`` ago (on the node's clock)
is stale, and in closed loop so is one stamped no later than the previous step went
out (it cannot show what that command did, and the bias would be judged against the
wrong command); the step then runs open loop, and the loss and the return of the mocap
are each said once. Pose waiting (closed loop): the pose that ends a period and the
clock tick that makes the next step due travel on different topics, so a due step is
held until a pose stamped at or after its due time arrives, for at most
``POSE_WAIT_S`` of wall time (in lock-step the clock holds still meanwhile). Then the
step uses the tip where the period ended, every run alike; a wait that runs out is
said (WARN) and counted (``late_poses``), and the step uses the latest pose.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from softarm_common.health import Health, Level
from softarm_common.periodic import PeriodicSchedule
from softarm_ik.control.controller import ControlStep, InverseController
from softarm_ik.control.plan import Plan

#: Closed loop: longest wall-clock wait for the pose that ends a period, s.
POSE_WAIT_S = 0.2


class PoseWait:
    """Holds a due step for the pose stamped at its due time, at most ``limit_s`` (wall)."""

    def __init__(
        self, limit_s: float = POSE_WAIT_S, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.limit_s = limit_s
        self._clock = clock
        self._since: float | None = None

    @property
    def waiting(self) -> bool:
        """Whether a step is being held (a pose arriving now should end the wait)."""
        return self._since is not None

    def hold(self, due_ns: int, pose_stamp_ns: int) -> bool:
        """Whether to hold the step due at ``due_ns``, given the latest pose's stamp."""
        if pose_stamp_ns >= due_ns:
            self._since = None
            return False
        now = self._clock()
        if self._since is None:
            self._since = now
        if now - self._since < self.limit_s:
            return True
        self._since = None
        return False


@dataclass
class TipPose:
    """The latest measured tip position, when it arrived (node clock) and its stamp, ns."""

    position_m: np.ndarray | None = None
    received_ns: int = 0
    stamp_ns: int = 0

    def fresh(self, now_ns: int, stale_s: float) -> bool:
        """Whether there is a pose and it arrived no more than ``stale_s`` before ``now_ns``."""
        return self.position_m is not None and now_ns - self.received_ns <= stale_s * 1e9


@dataclass(frozen=True)
class Notice:
    """A line for the node's log: ``severity`` is ``info``, ``warning`` or ``error``."""

    severity: str
    text: str


@dataclass(frozen=True)
class StepOutcome:
    """One step that went out: what to publish, log and report."""

    step: int
    label: str
    #: The target as planned or received (before projection into the workspace).
    requested_m: np.ndarray
    #: The fresh tip position the step used, or None (none, stale, or before the first period).
    measured_m: np.ndarray | None
    control: ControlStep
    health: Health
    notices: list[Notice] = field(default_factory=list)


@dataclass(frozen=True)
class Finished:
    """The last step's period has passed: the trajectory is done."""

    steps: int


class ControlLoop:
    """Steps of a ``Plan`` through an ``InverseController``, one every ``period_s``."""

    def __init__(
        self,
        controller: InverseController,
        plan: Plan,
        period_s: float,
        *,
        stale_s: float,
        pose_wait: PoseWait | None = None,
    ) -> None:
        self.controller = controller
        self.plan = plan
        self.stale_s = stale_s
        self.schedule = PeriodicSchedule.every(period_s, stop_step=plan.length)
        self.pose = TipPose()
        self.pose_wait = pose_wait or PoseWait()
        #: The mocap-stale warning is out (closed loop runs open loop until a fresh pose).
        self.stale = False
        self.done = False
        self.counts = {
            "projected": 0,
            "model_errors": 0,
            "closed_loop_steps": 0,
            "late_poses": 0,
            "clock_steps": 0,
            "polish_reverted": 0,
            "restarted": 0,
        }
        #: When the last step went out (node clock, ns).
        self._sent_ns: int | None = None

    @property
    def started(self) -> bool:
        """Whether the first step's time is fixed."""
        return self.schedule.started

    def start(self, now_ns: int) -> bool:
        """Make the first step due at ``now_ns``; False while there is nothing to aim at."""
        if not self.plan.ready:
            return False
        self.schedule.start(now_ns)
        return True

    def on_pose(self, position_m: np.ndarray, received_ns: int, stamp_ns: int) -> bool:
        """Keep a measured tip pose; True when a held step waits for it (look again now)."""
        self.pose = TipPose(position_m, received_ns, stamp_ns)
        return self.pose_wait.waiting

    def shift_clock(self, delta_ns: int) -> None:
        """The node's clock stepped by ``delta_ns``: keep every time on the new one."""
        self.counts["clock_steps"] += 1
        self.schedule.shift(delta_ns)
        pose = self.pose
        self.pose = TipPose(pose.position_m, pose.received_ns + delta_ns, pose.stamp_ns + delta_ns)
        if self._sent_ns is not None:
            self._sent_ns += delta_ns

    def stop(self) -> None:
        """End the run now: no step goes out after this (a task stopped, or the posture)."""
        self.done = True

    def on_target(self, target_m: np.ndarray) -> bool:
        """Take a target from the topic; False (ignored) while a trajectory runs."""
        return self.plan.set_target(target_m)

    def tick(self, now_ns: int) -> StepOutcome | Finished | None:
        """Run the step due at ``now_ns``, report the end, or None (nothing to do yet)."""
        if self.done or not self.started:
            return None
        if self.schedule.finished(now_ns):
            # The last command's period has passed: its result is measured and recorded.
            self.done = True
            return Finished(self.schedule.sent)
        step = self.schedule.due(now_ns)
        if step is None or self._awaiting_end_of_period(step):
            return None
        return self._run(step, now_ns)

    def _awaiting_end_of_period(self, step: int) -> bool:
        """Closed loop, after the first period: hold for the pose stamped at the step's time."""
        if not self.controller.closed_loop or step == 0 or self.pose.position_m is None:
            return False
        return self.pose_wait.hold(self.schedule.due_ns(step), self.pose.stamp_ns)

    def _measured(self, step: int, now_ns: int) -> tuple[np.ndarray | None, list[Notice]]:
        """The fresh tip position or None, and what to say when freshness changed."""
        fresh = self.pose.fresh(now_ns, self.stale_s)
        # Before the first period has passed there is nothing to measure yet.
        if not (self.controller.closed_loop and step > 0):
            return (self.pose.position_m if fresh else None), []
        notices = []
        before_last_step = (
            fresh and self._sent_ns is not None and (self.pose.stamp_ns <= self._sent_ns)
        )
        fresh = fresh and not before_last_step
        if fresh and self.pose.stamp_ns < self.schedule.due_ns(step):
            self.counts["late_poses"] += 1
            early_s = (self.schedule.due_ns(step) - self.pose.stamp_ns) / 1e9
            notices.append(
                Notice(
                    "warning",
                    f"step {step}: no tip_pose stamped at the end of the period within "
                    f"{self.pose_wait.limit_s} s: using the one stamped {early_s:.3f} s before it",
                )
            )
        if fresh == self.stale:
            if fresh:
                notices.append(Notice("info", "tip_pose is back: closed loop again"))
            else:
                why = (
                    f"no tip_pose since step {step - 1} went out"
                    if before_last_step
                    else f"no tip_pose in the last {self.stale_s} s"
                )
                notices.append(Notice("warning", f"{why}: closed loop falls back to open loop"))
            self.stale = not fresh
        return (self.pose.position_m if fresh else None), notices

    def _run(self, step: int, now_ns: int) -> StepOutcome:
        label, target = self.plan.at(step)
        measured, notices = self._measured(step, now_ns)
        control = self.controller.step(target, measured)
        self.counts["projected"] += control.projected
        self.counts["closed_loop_steps"] += control.closed_loop
        self.counts["polish_reverted"] += control.polish_reverted
        self.counts["restarted"] += control.restarted
        if control.projected:
            notices.append(
                Notice(
                    "warning",
                    f"step {step}: target {np.round(target, 4).tolist()} m is outside "
                    "the workspace: projected into it",
                )
            )
        if control.error:
            self.counts["model_errors"] += 1
            notices.append(Notice("error", f"step {step}: {control.error}"))
        health = self._health(step, control, measured)
        self.schedule.advance()
        self._sent_ns = now_ns
        return StepOutcome(step, label, target, measured, control, health, notices)

    def _health(self, step: int, control: ControlStep, measured: np.ndarray | None) -> Health:
        """The step on ``/diagnostics``: a model error, stale mocap, or tracking."""
        level = Level.ERROR if control.error else Level.WARN if self.stale else Level.OK
        message = control.error or ("mocap stale: open loop" if self.stale else "tracking")
        values: dict[str, object] = {
            "step": step,
            "closed_loop": self.controller.closed_loop,
            "bias_mm": np.round(self.controller.bias_m * 1000, 2).tolist(),
            **self.counts,
        }
        if self.controller.move_gain.enabled:
            values["move_gain"] = round(self.controller.move_gain.value, 3)
        if measured is not None:
            error_m = float(np.linalg.norm(measured - control.target_m))
            values["last_error_mm"] = round(error_m * 1000, 2)
        return Health(level, message, values)
