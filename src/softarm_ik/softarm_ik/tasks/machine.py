"""The task's step machine, without ROS: which target, when the step is over, what to do.

``TaskRun`` is what ``task_node`` runs. Its clock is the controller's own steps: each
``controller_state`` is one period. A state counts as a measured period of the
current step when the state before it was aimed at one of the step's targets (its
``measured`` tip is where that command took the arm; the controller projects each
target into the workspace, and so does this machine, so the two compare exactly).
After ``dwell`` such periods the step's error is the last one's, the step's action
(``grip``/``release``) is asked of the node, and the next step begins once the
effector answered. Bodies (``relative_to``, ``follow``) come through a resolver: a
body's position in ``softarm_base``, or None when it is lost.

A fault (the node's: valves vented, controller silent or failing; or the machine's:
the tip or a body lost too long, an effector refusal) stops the run: ``stop`` says
what the effector rule asks (release or keep) and records why, and the run never
moves again.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from softarm_ik.control.loop import Notice
from softarm_ik.control.trajectories import Workspace
from softarm_ik.tasks.follow import FollowFilter
from softarm_ik.tasks.taskfile import Step, Task

#: A body's position in ``softarm_base`` (m), or None when it is lost.
Resolver = Callable[[str], "np.ndarray | None"]
#: Two targets closer than this are the same target (the controller's projection of ours).
SAME_TARGET_M = 1e-6

WAITING, MOVING, ACTING, DONE, STOPPED = "waiting", "moving", "acting", "done", "stopped"


@dataclass
class StepResult:
    """What one step did: periods measured, its last error and its action's outcome."""

    index: int
    step: Step
    target_m: np.ndarray | None = None
    measured_m: np.ndarray | None = None
    periods: int = 0
    projected: bool = False
    action_outcome: str = ""

    @property
    def error_mm(self) -> float:
        """Distance of the last measured tip from its target, mm (NaN: not measured)."""
        if self.target_m is None or self.measured_m is None:
            return math.nan
        return float(np.linalg.norm(self.measured_m - self.target_m)) * 1000.0


@dataclass
class StopRequest:
    """Why the run stopped and what the effector rule asks before the valves vent."""

    reason: str
    release_effector: bool


@dataclass
class TaskRun:
    """Runs a ``Task`` one controller period at a time."""

    task: Task
    workspace: Workspace
    follow: FollowFilter
    #: Periods a step waits for its body before the task stops.
    body_wait_periods: int = 5
    #: Consecutive periods without a measured tip before the task stops (0: never).
    tip_lost_periods: int = 3
    phase: str = WAITING
    index: int = 0
    target_m: np.ndarray | None = None
    results: list[StepResult] = field(default_factory=list)
    pending_action: str = ""
    stop_request: StopRequest | None = None
    gripping: bool = False
    _issued: list[np.ndarray] = field(default_factory=list)
    _previous_in_step: bool = False
    _waited: int = 0
    _tip_missing: int = 0

    @property
    def step(self) -> Step:
        """The current step."""
        return self.task.steps[self.index]

    @property
    def result(self) -> StepResult:
        """The current step's result so far."""
        return self.results[-1]

    @property
    def finished(self) -> bool:
        """Whether the run is over (every step done, or stopped)."""
        return self.phase in (DONE, STOPPED)

    def start(self, resolve: Resolver) -> list[Notice]:
        """Begin the first step; until its target is known the phase stays ``waiting``."""
        if self.results:
            return []
        return self._begin(0, resolve)

    def retry_start(self, resolve: Resolver) -> bool:
        """Before the controller runs: try again to resolve the first step's target."""
        if self.phase == WAITING and self.results and self.target_m is None:
            self._aim(resolve)
        return self.target_m is not None

    def on_state(
        self, target_m: np.ndarray, measured_m: np.ndarray | None, resolve: Resolver
    ) -> list[Notice]:
        """One controller period: its state's target and measured tip (None: no mocap)."""
        if self.finished or not self.results:
            return []
        notices: list[Notice] = []
        counted = self._previous_in_step
        self._previous_in_step = self._aimed_here(target_m)
        if self.phase == ACTING:
            return notices
        if measured_m is None or not np.all(np.isfinite(measured_m)):
            self._tip_missing += 1
            if self.tip_lost_periods and self._tip_missing >= self.tip_lost_periods:
                return self.fault(f"no measured tip for {self._tip_missing} periods")
        else:
            self._tip_missing = 0
        if self.phase == WAITING:
            return self._wait_for_body(resolve)
        lost = False
        if self.step.follow:
            notices += self._follow(resolve)
            lost = self.follow.lost
            if lost:
                self._waited += 1
                if self._waited > self.body_wait_periods:
                    return notices + self.fault(
                        f"body {self.step.follow} lost for {self._waited} periods"
                    )
            else:
                self._waited = 0
        if counted and not lost:
            result = self.result
            result.periods += 1
            result.measured_m = measured_m
            if self.step.follow:
                result.target_m = self.target_m
            if result.periods >= self.step.dwell:
                notices.append(
                    Notice("info", f"step {self.index + 1} {self.step.name}: {_outcome(result)}")
                )
                notices += self._end_of_dwell(resolve)
        return notices

    def action_done(self, ok: bool, message: str, resolve: Resolver) -> list[Notice]:
        """The effector answered the step's action; the next step begins if it worked."""
        if self.phase != ACTING:
            return []
        action, self.pending_action = self.pending_action, ""
        self.result.action_outcome = f"{action}: {'ok' if ok else 'failed'} ({message})"
        if not ok:
            return self.fault(f"effector refused {action}: {message}")
        self.gripping = action == "grip"
        return [Notice("info", f"effector {action}: {message}"), *self._next(resolve)]

    def stop(self, reason: str) -> StopRequest:
        """Stop for ``reason`` (a fault or Ctrl-C); the first reason is the one kept."""
        if self.stop_request is None:
            release = self.task.on_stop == "release" and (
                self.gripping or self.pending_action == "grip"
            )
            self.stop_request = StopRequest(reason, release)
            if self.phase != DONE:
                self.phase = STOPPED
        return self.stop_request

    def fault(self, reason: str) -> list[Notice]:
        """Stop for ``reason`` and say so (the notice the node logs at ERROR)."""
        self.stop(reason)
        return [Notice("error", f"task {self.task.name} stops at step {self.index + 1}: {reason}")]

    def _end_of_dwell(self, resolve: Resolver) -> list[Notice]:
        if self.step.action == "none":
            return self._next(resolve)
        self.phase = ACTING
        self.pending_action = self.step.action
        return []

    def _next(self, resolve: Resolver) -> list[Notice]:
        if self.index + 1 >= len(self.task.steps):
            self.phase = DONE
            return [Notice("info", f"task {self.task.name} done: {len(self.results)} steps")]
        return self._begin(self.index + 1, resolve)

    def _begin(self, index: int, resolve: Resolver) -> list[Notice]:
        self.index = index
        self.results.append(StepResult(index, self.step))
        self._issued = []
        self._waited = 0
        self._previous_in_step = False
        self.phase = WAITING
        if self.step.follow:
            self.follow.reset(self.target_m)
        notices = [
            Notice("info", f"step {index + 1}/{len(self.task.steps)} {self.step.describe()}")
        ]
        return notices + self._aim(resolve)

    def _aim(self, resolve: Resolver) -> list[Notice]:
        """Fix the step's target if its body allows; the phase becomes ``moving``."""
        step = self.step
        if step.follow:
            notices = self._follow(resolve)
            if self.follow.lost or self.follow.target_m is None:
                return notices
        elif step.relative_to:
            body = resolve(step.relative_to)
            if body is None:
                return []
            notices = self._set_target(body + step.offset_m)
        else:
            assert step.target_m is not None
            notices = self._set_target(step.target_m)
        self.phase = MOVING
        return notices

    def _wait_for_body(self, resolve: Resolver) -> list[Notice]:
        notices = self._aim(resolve)
        if self.phase == WAITING:
            self._waited += 1
            if self._waited == 1:
                notices.append(
                    Notice("warning", f"step {self.step.name}: waiting for body {self.step.body}")
                )
            if self._waited > self.body_wait_periods:
                return notices + self.fault(
                    f"body {self.step.body} not tracked for {self._waited} periods"
                )
        return notices

    def _set_target(self, requested_m: np.ndarray) -> list[Notice]:
        target, inside = self.workspace.project(requested_m)
        self.target_m = target
        self._issued.append(target)
        self.result.target_m = target
        if inside:
            return []
        self.result.projected = True
        return [
            Notice(
                "warning",
                f"step {self.step.name}: target {np.round(requested_m, 4).tolist()} m is "
                f"outside the workspace: projected to {np.round(target, 4).tolist()} m "
                f"({np.linalg.norm(target - requested_m) * 1000:.1f} mm away)",
            )
        ]

    def _follow(self, resolve: Resolver) -> list[Notice]:
        step = self.step
        update = self.follow.update(resolve(step.follow), step.offset_m)
        notices: list[Notice] = []
        if update is None:
            return notices
        if update.newly_lost:
            notices.append(
                Notice(
                    "warning",
                    f"step {step.name}: body {step.follow} lost: holding the target at "
                    f"{np.round(update.target_m, 4).tolist()} m",
                )
            )
        if update.recovered:
            notices.append(Notice("info", f"step {step.name}: body {step.follow} is back"))
        if update.projected:
            self.result.projected = True
        self.target_m = update.target_m
        self.result.target_m = update.target_m
        self._issued.append(update.target_m)
        return notices

    def _aimed_here(self, target_m: np.ndarray) -> bool:
        return any(
            float(np.linalg.norm(target_m - issued)) <= SAME_TARGET_M for issued in self._issued
        )


def _outcome(result: StepResult) -> str:
    error = result.error_mm
    measured = "not measured" if math.isnan(error) else f"error {error:.1f} mm"
    return f"{result.periods} periods, {measured}"
