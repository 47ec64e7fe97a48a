"""The controller step against an analytic arm: safety, projection, closed-loop correction."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_ik.control.controller import InverseController
from softarm_ik.control.span import PressureSpan
from softarm_ik.control.trajectories import Workspace

RNG = np.random.default_rng(4)
A = RNG.normal(0, 4e-4, (3, 6))  # metres per kPa
C_TRUE = np.array([0.01, -0.02, 0.30])


class LinearModel:
    """F(u) = A u + c, memoryless; G solves it by least squares. ``offset`` is its error."""

    window = 3
    pressure_span = None

    def __init__(self, offset: np.ndarray | None = None, fail: bool = False) -> None:
        self.c = C_TRUE + (np.zeros(3) if offset is None else offset)
        self.fail = fail

    def forward(self, pressure_window_kpa: np.ndarray) -> np.ndarray:
        return A @ pressure_window_kpa[-1] + self.c

    def jacobian(self, pressure_window_kpa: np.ndarray) -> np.ndarray:
        return A

    def inverse(self, target_m, pressure_history_kpa, position_history_m) -> np.ndarray:
        assert position_history_m.shape == (3, 3) and pressure_history_kpa.shape == (3, 6)
        if self.fail:
            return np.full(6, np.nan)
        u, *_ = np.linalg.lstsq(A, target_m - self.c, rcond=None)
        return u + 125.0 - np.linalg.pinv(A) @ (A @ np.full(6, 125.0))


def plant(u: np.ndarray) -> np.ndarray:
    return A @ u + C_TRUE


def workspace() -> Workspace:
    return Workspace.from_positions(np.array([plant(u) for u in RNG.uniform(50, 200, (500, 6))]))


def track(controller: InverseController, targets: np.ndarray) -> np.ndarray:
    errors, measured = [], None
    for target in targets:
        step = controller.step(target, measured)
        assert (step.pressure_kpa >= 0).all() and (step.pressure_kpa <= 250).all()
        measured = plant(step.pressure_kpa)
        errors.append(np.linalg.norm(measured - step.target_m))
    return np.array(errors)


def test_closed_loop_removes_what_the_model_gets_wrong() -> None:
    space = workspace()
    targets = space.map_path(
        np.column_stack([np.cos(np.linspace(0, 6, 30)), np.sin(np.linspace(0, 6, 30))]), fill=0.4
    )
    offset = np.array([0.008, -0.006, 0.004])  # 11 mm of model error
    open_loop = track(InverseController(LinearModel(offset), space), targets)
    closed = InverseController(LinearModel(offset), space, closed_loop=True)
    closed_loop = track(closed, targets)
    assert np.allclose(open_loop, np.linalg.norm(offset), atol=1e-3)
    assert closed_loop[-10:].mean() < 0.1 * open_loop[-10:].mean()
    assert np.allclose(closed.bias_m, -offset, atol=1e-3)


def test_no_measurement_means_open_loop() -> None:
    space = workspace()
    controller = InverseController(LinearModel(np.array([0.01, 0, 0])), space, closed_loop=True)
    target = space.map_path(np.array([[0.0, 0.0]]))[0]
    step = controller.step(target, None)
    assert not step.closed_loop
    step = controller.step(target, np.array([np.nan, 0, 0]))
    assert not step.closed_loop and np.allclose(controller.bias_m, 0)


def test_commands_never_exceed_the_limit_and_nan_holds_the_last_command() -> None:
    space = workspace()
    controller = InverseController(LinearModel(), space, max_pressure_kpa=120.0)
    far = space.center_m + 10 * space.axes[0]
    step = controller.step(far)
    assert step.projected and step.pressure_kpa.max() <= 120.0
    held = step.pressure_kpa
    controller.session.model = LinearModel(fail=True)
    failed = controller.step(space.center_m)
    assert failed.error and np.array_equal(failed.pressure_kpa, held)


def test_limits_are_checked() -> None:
    with pytest.raises(ConfigError, match="max_pressure_kpa"):
        InverseController(LinearModel(), workspace(), max_pressure_kpa=300)


class PlayPlant:
    """The linear arm behind a play (backlash) of ``width_kpa`` per actuator: hysteresis.

    Each actuator's effective pressure follows the command only once the command has
    moved ``width_kpa / 2`` past it, so loading and unloading take different pressures
    to the same tip: what a memoryless model cannot know and the closed loop must fix.
    """

    def __init__(self, width_kpa: float) -> None:
        self.half = width_kpa / 2
        self.effective = np.full(6, 125.0)

    def __call__(self, u: np.ndarray) -> np.ndarray:
        self.effective = np.clip(self.effective, u - self.half, u + self.half)
        return A @ self.effective + C_TRUE


def track_plant(controller: InverseController, targets: np.ndarray, plant_) -> np.ndarray:
    errors, measured = [], None
    for target in targets:
        step = controller.step(target, measured)
        measured = plant_(step.pressure_kpa)
        errors.append(np.linalg.norm(measured - step.target_m))
    return np.array(errors)


def test_closed_loop_tracks_a_hysteretic_plant_and_never_does_worse() -> None:
    space = workspace()
    angles = np.linspace(0, 4 * np.pi, 60)  # two laps: every actuator reverses
    targets = space.map_path(np.column_stack([np.cos(angles), np.sin(angles)]), fill=0.5)
    offset = np.array([0.004, -0.003, 0.002])
    open_loop = track_plant(InverseController(LinearModel(offset), space), targets, PlayPlant(40))
    closed = InverseController(LinearModel(offset), space, closed_loop=True)
    closed_loop = track_plant(closed, targets, PlayPlant(40))
    assert open_loop[10:].mean() > 4e-3  # the play costs the open loop millimetres
    assert closed_loop[10:].mean() < 0.35 * open_loop[10:].mean()
    assert closed_loop[5:].max() <= open_loop[5:].max()


def test_closed_loop_solves_from_the_last_command_not_from_g() -> None:
    """With F exact up to an offset, one closed-loop step lands on the next target."""
    space = workspace()
    targets = space.map_path(np.array([[0.0, 0.0], [0.2, 0.1]]), fill=0.4)
    offset = np.array([0.006, 0.0, -0.004])
    controller = InverseController(
        LinearModel(offset), space, closed_loop=True, refine_iterations=10, refine_damping=1e-6
    )
    first = controller.step(targets[0])
    second = controller.step(targets[1], plant(first.pressure_kpa))
    assert np.linalg.norm(plant(second.pressure_kpa) - targets[1]) < 1e-4
    assert np.allclose(controller.bias_m, -offset, atol=1e-6)


class AimRecorder(LinearModel):
    """G that notes the aim it is asked for."""

    def __init__(self, offset: np.ndarray) -> None:
        super().__init__(offset)
        self.aims: list[np.ndarray] = []

    def inverse(self, target_m, pressure_history_kpa, position_history_m) -> np.ndarray:
        self.aims.append(np.array(target_m))
        return super().inverse(target_m, pressure_history_kpa, position_history_m)


@pytest.mark.parametrize("gain", [0.0, 0.5, 1.0])
def test_g_is_aimed_off_the_target_by_the_share_of_the_bias(gain: float) -> None:
    """G's reference aims at target - gain * bias; the solve still lands on the target."""
    space = workspace()
    targets = space.map_path(np.array([[0.0, 0.0], [0.2, 0.1]]), fill=0.4)
    offset = np.array([0.006, 0.0, -0.004])
    model = AimRecorder(offset)
    controller = InverseController(model, space, closed_loop=True, reference_bias_gain=gain)
    first = controller.step(targets[0])
    second = controller.step(targets[1], plant(first.pressure_kpa))
    assert np.allclose(model.aims[0], targets[0])  # open loop: no bias yet
    assert np.allclose(controller.bias_m, -offset, atol=1e-6)
    assert np.allclose(model.aims[-1], targets[1] + gain * offset)
    assert np.linalg.norm(plant(second.pressure_kpa) - targets[1]) < 1e-3
    with pytest.raises(ConfigError, match="reference_bias_gain"):
        InverseController(model, space, reference_bias_gain=1.5)


class WrongInverse(LinearModel):
    """G off by 40 kPa on alternate channels: a pull toward it moves the tip."""

    def inverse(self, target_m, pressure_history_kpa, position_history_m) -> np.ndarray:
        exact = super().inverse(target_m, pressure_history_kpa, position_history_m)
        return exact + 40.0 * np.array([1, -1, 1, -1, 1, -1])


def test_polish_closes_the_gap_a_pull_toward_a_wrong_inverse_leaves() -> None:
    """Under damping, the pull toward G leaks into the tip; the polish takes it back out."""
    space = workspace()
    targets = space.map_path(np.array([[0.0, 0.0], [0.3, -0.2]]), fill=0.4)
    gaps = {}
    for polish in (0, 5):
        model = WrongInverse(np.array([0.006, 0.0, -0.004]))
        controller = InverseController(model, space, closed_loop=True, polish_iterations=polish)
        first = controller.step(targets[0])
        second = controller.step(targets[1], plant(first.pressure_kpa))
        assert not second.polish_reverted
        gaps[polish] = np.linalg.norm(plant(second.pressure_kpa) - targets[1])
    assert gaps[0] > 3e-3  # the shipped damping and pull alone stop millimetres short
    assert gaps[5] < 1e-3  # POLISH_TOLERANCE_M
    with pytest.raises(ConfigError, match="polish_iterations"):
        InverseController(LinearModel(), space, polish_iterations=-1)


def test_a_standing_target_gets_the_longer_polish() -> None:
    """The lead-in's steps aim at one point: there the polish may run longer.

    With no polish on a moving target the pull toward a wrong G stops millimetres short
    (the test above); the steps that follow at the same target close the gap only with
    ``standing_polish_iterations``.
    """
    space = workspace()
    targets = space.map_path(np.array([[0.0, 0.0], [0.3, -0.2]]), fill=0.4)
    gaps = {}
    for standing in (0, 5):
        controller = InverseController(
            WrongInverse(np.array([0.006, 0.0, -0.004])),
            space,
            closed_loop=True,
            polish_iterations=0,
            standing_polish_iterations=standing,
        )
        sent = controller.step(targets[0])
        for _ in range(3):
            sent = controller.step(targets[1], plant(sent.pressure_kpa))
            gaps.setdefault(standing, []).append(
                np.linalg.norm(plant(sent.pressure_kpa) - targets[1])
            )
    assert gaps[0][0] > 3e-3 and gaps[5][0] > 3e-3  # a moving target: no polish for either
    assert min(gaps[0][1:]) > 2e-3
    assert max(gaps[5][1:]) < 1e-3  # POLISH_TOLERANCE_M
    with pytest.raises(ConfigError, match="standing_polish_iterations"):
        InverseController(LinearModel(), space, standing_polish_iterations=51)


class SlopeTurnsAfter(WrongInverse):
    """F's sensitivity points the wrong way from its ``honest``-th call on.

    As the one-sided slope of F across a kink of its play operators does: each polish
    step is linearised where the last one ended, and there it leads away from the aim.
    """

    def __init__(self, offset: np.ndarray, honest: int) -> None:
        super().__init__(offset)
        self.honest = honest
        self.calls = 0

    def jacobian(self, pressure_window_kpa: np.ndarray) -> np.ndarray:
        self.calls += 1
        return A if self.calls <= self.honest else -A


def test_a_polish_that_f_says_walked_off_sends_the_best_iterate_it_passed() -> None:
    space = workspace()
    targets = space.map_path(np.array([[0.0, 0.0], [0.3, -0.2]]), fill=0.4)
    sent = {}
    for regress_m in (1.0, 2e-3):
        model = SlopeTurnsAfter(np.array([0.006, 0.0, -0.004]), honest=6)
        controller = InverseController(model, space, closed_loop=True, polish_regress_m=regress_m)
        first = controller.step(targets[0])
        model.calls = 0  # the second step's solve: five refine iterations, then the polish
        second = controller.step(targets[1], plant(first.pressure_kpa))
        sent[regress_m] = second
    walked_off, kept = sent[1.0], sent[2e-3]
    # F is right here about the plant's moves: what F says of the result, the arm does.
    assert not walked_off.polish_reverted
    assert np.linalg.norm(walked_off.predicted_m - targets[1]) > 5e-3
    assert kept.polish_reverted
    # The best iterate: the first polish step, linearised honestly, from 3 mm to about 1.
    assert np.linalg.norm(kept.predicted_m - targets[1]) < 1.5e-3
    assert np.linalg.norm(plant(kept.pressure_kpa) - targets[1]) < 1.5e-3
    with pytest.raises(ConfigError, match="polish_regress_m"):
        InverseController(LinearModel(), space, polish_regress_m=-1e-3)


class DeadZone(LinearModel):
    """F moves the tip only with the pressure above 40 kPa, as an actuator that is still
    slack; G knows nothing of it (the linear answer, well above the zone)."""

    ZONE_KPA = 40.0

    def forward(self, pressure_window_kpa: np.ndarray) -> np.ndarray:
        return A @ np.maximum(pressure_window_kpa[-1] - self.ZONE_KPA, 0.0) + self.c

    def jacobian(self, pressure_window_kpa: np.ndarray) -> np.ndarray:
        return A * (pressure_window_kpa[-1] > self.ZONE_KPA)


def test_a_solve_stalled_where_f_is_flat_is_tried_again_from_g() -> None:
    """From a command in the dead zone F's slope is zero: only a restart reaches the aim."""
    space = workspace()
    target = space.map_path(np.array([[0.1, 0.1]]), fill=0.4)[0]
    rest = np.full(6, 20.0)
    sent = {}
    for restart_m in (None, 3e-3):
        model = DeadZone()
        controller = InverseController(
            model, space, closed_loop=True, null_space_gain=0.0, restart_m=restart_m
        )
        controller.reset(rest)
        sent[restart_m] = controller.step(target, model.forward(rest[None]))
    stalled, restarted = sent[None], sent[3e-3]
    assert not stalled.restarted and np.array_equal(stalled.pressure_kpa, rest)
    assert restarted.restarted
    reached = DeadZone().forward(restarted.pressure_kpa[None])
    assert np.linalg.norm(reached - target) < 1e-3
    with pytest.raises(ConfigError, match="restart_m"):
        InverseController(LinearModel(), space, restart_m=0.0)


#: The span a campaign covered: the three directions of the six that move F's tip.
SPAN = PressureSpan(np.full(6, 125.0), np.linalg.qr(A.T)[0])
#: What the arm does outside that span, which F never saw and so does not know.
B_UNSEEN = RNG.normal(0, 4e-4, (3, 6))


def unseen_plant(u: np.ndarray) -> np.ndarray:
    """The arm F was fitted on inside ``SPAN``, moving otherwise outside it."""
    return plant(u) + B_UNSEEN @ (u - SPAN.project(u))


class OffSpanInverse(LinearModel):
    """G answers up to 60 kPa outside the span (where F's tip does not move), along x."""

    def __init__(self, span: PressureSpan | None) -> None:
        super().__init__(np.array([0.004, -0.003, 0.002]))
        self.pressure_span = span
        outside = np.linalg.svd(SPAN.basis, full_matrices=True)[0][:, 3:]
        self.away = outside @ np.array([1.0, -1.0, 0.5])

    def inverse(self, target_m, pressure_history_kpa, position_history_m) -> np.ndarray:
        exact = super().inverse(target_m, pressure_history_kpa, position_history_m)
        return exact + 60.0 * np.tanh((target_m[0] - C_TRUE[0]) / 0.02) * self.away


def test_the_pull_toward_g_stays_in_the_span_the_models_were_trained_on() -> None:
    """Off the span F is blind; pulling toward G's answer there costs millimetres."""
    space = workspace()
    angles = np.linspace(0, 4 * np.pi, 60)
    targets = space.map_path(np.column_stack([np.cos(angles), np.sin(angles)]), fill=0.5)
    errors, outside = {}, {}
    for span in (None, SPAN):
        # G aimed off by the whole bias, where this G drags the commands furthest.
        controller = InverseController(
            OffSpanInverse(span), space, closed_loop=True, reference_bias_gain=1.0
        )
        errors[span is None], measured, gaps = [], None, []
        for target in targets:
            step = controller.step(target, measured)
            measured = unseen_plant(step.pressure_kpa)
            errors[span is None].append(np.linalg.norm(measured - step.target_m))
            gaps.append(np.linalg.norm(step.pressure_kpa - SPAN.project(step.pressure_kpa)))
        outside[span is None] = np.mean(gaps[10:])
    assert outside[True] > 20.0  # kPa: dragged out of the span by G
    assert outside[False] < 1e-6  # the reference's projection keeps every command in it
    assert np.mean(errors[True][10:]) > 10e-3  # where F is blind, the loop is too
    assert np.mean(errors[False][10:]) < 1e-4


def steep_plant(u: np.ndarray) -> np.ndarray:
    """An arm that moves 2.5 times as far as F says, equal to it at 125 kPa on every channel."""
    return plant(np.full(6, 125.0)) + 2.5 * A @ (u - 125.0)


def test_the_move_gain_keeps_the_loop_stable_where_the_arm_moves_further_than_f_says() -> None:
    """Aimed at the whole gap, each step overshoots by 1.5 of it: the error grows."""
    space = workspace()
    angles = np.linspace(0, 2 * np.pi, 40)
    targets = space.map_path(np.column_stack([np.cos(angles), np.sin(angles)]), fill=0.3)
    errors, gains = {}, {}
    for move_gain_max in (1.0, 3.0):
        controller = InverseController(
            LinearModel(), space, closed_loop=True, move_gain_max=move_gain_max
        )
        errors[move_gain_max] = track_plant(controller, targets, steep_plant)
        gains[move_gain_max] = controller.move_gain.value
    assert errors[1.0][10:].mean() > 0.1  # the default diverges to the pressure limits
    assert errors[3.0][10:].mean() < 3e-3
    assert gains[1.0] == 1.0
    # Below the true 2.5 (the prior weighs against these 2-mm predicted moves), above the
    # 1.25 at which the loop's overshoot (2.5 / gain - 1 of the gap) would stop shrinking.
    assert 1.25 < gains[3.0] < 2.5
    with pytest.raises(ConfigError, match="move_gain_max"):
        InverseController(LinearModel(), space, move_gain_max=0.5)


def test_the_span_radius_bounds_how_far_a_command_leaves_the_training_span() -> None:
    """A campaign that moved the tip in a plane: targets off it need pressures off the span."""
    space = workspace()
    angles = np.linspace(0, 4 * np.pi, 40)
    targets = space.map_path(np.column_stack([np.cos(angles), np.sin(angles)]), fill=0.5)
    plane = PressureSpan(np.full(6, 125.0), SPAN.basis[:, :2])
    outside = {}
    for radius in (None, 5.0):
        model = LinearModel(np.array([0.004, -0.003, 0.002]))
        model.pressure_span = plane
        controller = InverseController(model, space, closed_loop=True, span_radius_kpa=radius)
        measured, gaps = None, []
        for target in targets:
            step = controller.step(target, measured)
            measured = plant(step.pressure_kpa)
            if step.closed_loop:  # the open loop's first step is G's, as in the paper
                gaps.append(np.linalg.norm(step.pressure_kpa - plane.project(step.pressure_kpa)))
        outside[radius] = max(gaps)
    assert outside[None] > 10.0
    assert outside[5.0] <= 5.0 + 1e-9
    with pytest.raises(ConfigError, match="span_radius_kpa"):
        InverseController(LinearModel(), space, span_radius_kpa=0.0)
