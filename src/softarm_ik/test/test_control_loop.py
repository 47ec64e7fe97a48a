"""ControlLoop: cadence, pose freshness, waiting for the end-of-period pose, health."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_common.health import Level
from softarm_ik.control.controller import ControlStep
from softarm_ik.control.loop import POSE_WAIT_S, ControlLoop, Finished, PoseWait, StepOutcome
from softarm_ik.control.move_gain import MoveGain
from softarm_ik.control.plan import Plan
from softarm_ik.control.trajectories import LEAD_IN

S = 1_000_000_000
T0 = 10 * S


class FakeController:
    """Records what each step was given; projects nothing unless told, never fails unless told."""

    def __init__(self, closed_loop: bool) -> None:
        self.closed_loop = closed_loop
        self.bias_m = np.zeros(3)
        self.move_gain = MoveGain()
        self.calls: list[tuple[np.ndarray, np.ndarray | None]] = []
        self.projected = False
        self.error = ""

    def step(self, target_m: np.ndarray, measured_m: np.ndarray | None = None) -> ControlStep:
        self.calls.append((target_m, measured_m))
        used = self.closed_loop and measured_m is not None
        return ControlStep(
            np.full(6, 100.0), target_m, target_m, used, self.projected, error=self.error
        )


class FakeClock:
    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


def loop_of(
    n_targets: int = 3, *, closed_loop: bool = False, stale_s: float = 4.5, clock=None
) -> tuple[ControlLoop, FakeController]:
    targets = [(LEAD_IN, np.zeros(3))] + [
        ("circle", np.array([0.01 * k, 0.0, 0.3])) for k in range(1, n_targets)
    ]
    controller = FakeController(closed_loop)
    loop = ControlLoop(
        controller,  # type: ignore[arg-type]
        Plan("circle", targets),
        3.0,
        stale_s=stale_s,
        pose_wait=PoseWait(clock=clock or FakeClock()),
    )
    assert loop.start(T0)
    return loop, controller


def step_at(loop: ControlLoop, now_ns: int) -> StepOutcome:
    outcome = loop.tick(now_ns)
    assert isinstance(outcome, StepOutcome), outcome
    return outcome


def test_one_step_per_period_then_finished_after_the_last_period() -> None:
    loop, controller = loop_of(3)
    first = step_at(loop, T0)
    assert (first.step, first.label) == (0, LEAD_IN)
    assert loop.tick(T0 + 1) is None  # not twice in a period
    assert loop.tick(T0 + 3 * S - 1) is None
    assert step_at(loop, T0 + 3 * S).step == 1
    assert step_at(loop, T0 + 6 * S + 20_000_000).step == 2
    assert loop.tick(T0 + 9 * S - 1) is None  # the last period is still running
    assert loop.tick(T0 + 9 * S) == Finished(3)
    assert loop.done and loop.tick(T0 + 100 * S) is None
    assert [target.tolist() for target, _ in controller.calls][1] == [0.01, 0.0, 0.3]


def test_following_starts_only_once_a_target_arrived() -> None:
    controller = FakeController(closed_loop=False)
    loop = ControlLoop(controller, Plan(), 3.0, stale_s=4.5)  # type: ignore[arg-type]
    assert not loop.start(T0) and not loop.started
    assert loop.tick(T0) is None
    assert loop.on_target(np.array([0.0, 0.01, 0.3]))
    assert loop.start(T0 + S)
    outcome = step_at(loop, T0 + S)
    assert outcome.label == "target" and outcome.requested_m.tolist() == [0.0, 0.01, 0.3]
    for k in range(1, 50):
        assert step_at(loop, T0 + S + k * 3 * S).step == k  # no end


def step_after_wait(loop: ControlLoop, clock: FakeClock, now_ns: int) -> StepOutcome:
    """A closed-loop step whose end-of-period pose never comes: held, then run."""
    assert loop.tick(now_ns) is None
    clock.now_s += 1.0
    return step_at(loop, now_ns)


def test_a_stale_pose_makes_the_step_open_loop_and_says_so_once() -> None:
    clock = FakeClock()
    loop, controller = loop_of(6, closed_loop=True, stale_s=4.5, clock=clock)
    step_at(loop, T0)
    loop.on_pose(np.array([0.0, 0.0, 0.3]), T0 + 3 * S, T0 + 3 * S)
    fresh = step_at(loop, T0 + 3 * S)
    assert fresh.measured_m is not None and fresh.notices == []
    assert fresh.health.level == Level.OK and fresh.health.message == "tracking"
    # No pose since: the one stamped when step 1 went out cannot show what step 1 did,
    # though it arrived only 3 s ago.
    stale = step_after_wait(loop, clock, T0 + 6 * S)
    assert stale.measured_m is None and controller.calls[-1][1] is None
    assert [(n.severity, n.text) for n in stale.notices] == [
        ("warning", "no tip_pose since step 1 went out: closed loop falls back to open loop")
    ]
    assert stale.health.level == Level.WARN
    assert stale.health.message == "mocap stale: open loop"
    assert "last_error_mm" not in stale.health.values
    for due_s in (9, 12):
        still = step_after_wait(loop, clock, T0 + due_s * S)
        assert still.measured_m is None and still.notices == []  # said once
        assert still.health.level == Level.WARN
    # The mocap comes back: said once, closed loop again.
    loop.on_pose(np.array([0.0, 0.0, 0.3]), T0 + 15 * S, T0 + 15 * S)
    back = step_at(loop, T0 + 15 * S)
    assert back.measured_m is not None
    assert [(n.severity, n.text) for n in back.notices] == [
        ("info", "tip_pose is back: closed loop again")
    ]
    assert back.health.level == Level.OK


def test_a_pose_that_arrived_too_long_ago_is_stale_though_taken_after_the_last_step() -> None:
    clock = FakeClock()
    loop, controller = loop_of(3, closed_loop=True, stale_s=1.0, clock=clock)
    step_at(loop, T0)
    loop.on_pose(np.array([0.0, 0.0, 0.3]), T0 + S, T0 + S)
    stale = step_after_wait(loop, clock, T0 + 3 * S)
    assert stale.measured_m is None and controller.calls[-1][1] is None
    assert [(n.severity, n.text) for n in stale.notices] == [
        ("warning", "no tip_pose in the last 1.0 s: closed loop falls back to open loop")
    ]


def test_open_loop_never_reports_mocap_freshness() -> None:
    loop, _ = loop_of(3, closed_loop=False, stale_s=0.1)
    step_at(loop, T0)
    outcome = step_at(loop, T0 + 3 * S)
    assert outcome.measured_m is None and outcome.notices == []
    assert outcome.health.level == Level.OK


def test_a_pose_stamped_at_the_end_of_the_period_is_waited_for_and_taken() -> None:
    clock = FakeClock()
    loop, controller = loop_of(3, closed_loop=True, clock=clock)
    step_at(loop, T0)
    # A pose from inside the first period is there; the clock reaches the next step.
    older = np.array([0.0, 0.0, 0.29])
    assert not loop.on_pose(older, T0 + 2 * S, T0 + 2 * S + 500_000_000)
    assert loop.tick(T0 + 3 * S) is None  # held: the pose ending the period is on its way
    assert loop.pose_wait.waiting
    clock.now_s += 0.05
    assert loop.tick(T0 + 3 * S) is None
    end = np.array([0.0, 0.0, 0.31])
    assert loop.on_pose(end, T0 + 3 * S, T0 + 3 * S)  # it ends the wait: look again
    outcome = step_at(loop, T0 + 3 * S)
    assert outcome.measured_m is end and controller.calls[-1][1] is end
    assert not loop.pose_wait.waiting


def test_the_wait_is_bounded_then_the_older_pose_is_used() -> None:
    clock = FakeClock()
    loop, controller = loop_of(3, closed_loop=True, clock=clock)
    step_at(loop, T0)
    older = np.array([0.0, 0.0, 0.29])
    loop.on_pose(older, T0 + 2 * S, T0 + 2 * S)
    assert loop.tick(T0 + 3 * S) is None  # the wait starts at 0 s on the wall clock
    clock.now_s = POSE_WAIT_S - 0.001
    assert loop.tick(T0 + 3 * S) is None
    clock.now_s = POSE_WAIT_S
    outcome = step_at(loop, T0 + 3 * S)  # gave up waiting: the last pose it has
    assert outcome.measured_m is older and controller.calls[-1][1] is older
    assert [(n.severity, n.text) for n in outcome.notices] == [
        (
            "warning",
            f"step 1: no tip_pose stamped at the end of the period within {POSE_WAIT_S} s: "
            "using the one stamped 1.000 s before it",
        )
    ]
    assert outcome.health.values["late_poses"] == 1
    # The next step waits afresh, for its own bound.
    assert loop.tick(T0 + 6 * S) is None
    assert loop.pose_wait.waiting


def test_no_wait_on_the_first_step_without_a_pose_or_in_open_loop() -> None:
    loop, _ = loop_of(3, closed_loop=True)
    assert step_at(loop, T0 + 3 * S // 2).step == 0
    assert step_at(loop, T0 + 3 * S).step == 1  # no pose at all: nothing to wait for
    # A pose from before the start: the first step does not wait for a later one.
    first, _ = loop_of(3, closed_loop=True)
    first.on_pose(np.zeros(3), T0 - S, T0 - S)
    assert step_at(first, T0).step == 0
    open_loop, _ = loop_of(3, closed_loop=False)
    open_loop.on_pose(np.zeros(3), T0, T0)
    step_at(open_loop, T0)
    assert step_at(open_loop, T0 + 3 * S).step == 1


def test_pose_wait_alone() -> None:
    clock = FakeClock()
    wait = PoseWait(limit_s=0.2, clock=clock)
    assert not wait.hold(due_ns=100, pose_stamp_ns=100)
    assert wait.hold(due_ns=200, pose_stamp_ns=100) and wait.waiting
    clock.now_s = 0.199
    assert wait.hold(due_ns=200, pose_stamp_ns=100)
    clock.now_s = 0.2
    assert not wait.hold(due_ns=200, pose_stamp_ns=100) and not wait.waiting


def test_projection_and_model_errors_are_counted_and_reported() -> None:
    loop, controller = loop_of(4, closed_loop=False)
    controller.projected = True
    outcome = step_at(loop, T0)
    assert [n.severity for n in outcome.notices] == ["warning"]
    assert outcome.notices[0].text.startswith("step 0: target [0.0, 0.0, 0.0] m is outside")
    assert outcome.health.values["projected"] == 1
    controller.projected, controller.error = False, "the model returned a non-finite value"
    failed = step_at(loop, T0 + 3 * S)
    assert [(n.severity, n.text) for n in failed.notices] == [
        ("error", "step 1: the model returned a non-finite value")
    ]
    assert failed.health.level == Level.ERROR
    assert failed.health.message == "the model returned a non-finite value"
    assert failed.health.values["model_errors"] == 1 and failed.health.values["step"] == 1


def test_health_reports_the_tracking_error_of_a_measured_step() -> None:
    loop, _ = loop_of(3, closed_loop=True)
    step_at(loop, T0)
    loop.on_pose(np.array([0.01, 0.003, 0.3]), T0 + 3 * S, T0 + 3 * S)
    outcome = step_at(loop, T0 + 3 * S)
    # The target of step 1 is (0.01, 0, 0.3): 3 mm away.
    assert outcome.health.values["last_error_mm"] == pytest.approx(3.0)
    assert outcome.health.values["closed_loop_steps"] == 1
    assert outcome.health.values["bias_mm"] == [0.0, 0.0, 0.0]
    assert "move_gain" not in outcome.health.values  # off by default


def test_health_shows_the_move_gain_when_it_is_on() -> None:
    loop, controller = loop_of(3, closed_loop=True)
    controller.move_gain = MoveGain(max_gain=3.0)
    controller.move_gain.update(np.array([0.01, 0, 0]), np.array([0.02, 0, 0]))
    outcome = step_at(loop, T0)
    assert outcome.health.values["move_gain"] == round(controller.move_gain.value, 3) > 1.0


def test_a_step_of_the_clock_moves_the_schedule_and_the_pose_with_it() -> None:
    loop, controller = loop_of(4, closed_loop=True)
    step_at(loop, T0)
    end = np.array([0.0, 0.0, 0.31])
    loop.on_pose(end, T0 + 3 * S, T0 + 3 * S)
    loop.shift_clock(60 * S)  # NTP stepped the system clock a minute forward
    assert loop.tick(T0 + 3 * S + S // 20) is None  # the old due time: nothing yet
    outcome = step_at(loop, T0 + 63 * S)
    # The pose that ended the period is still fresh and still ends it, on the new clock.
    assert outcome.step == 1 and outcome.measured_m is end and outcome.notices == []
    assert controller.calls[-1][1] is end
    assert loop.tick(T0 + 63 * S + S // 20) is None  # one step, not a burst
    assert outcome.health.values["clock_steps"] == 1
