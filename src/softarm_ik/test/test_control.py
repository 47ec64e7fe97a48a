"""The controller step against an analytic arm: safety, projection, closed-loop correction."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_ik.control.controller import InverseController
from softarm_ik.control.trajectories import Workspace

RNG = np.random.default_rng(4)
A = RNG.normal(0, 4e-4, (3, 6))  # metres per kPa
C_TRUE = np.array([0.01, -0.02, 0.30])


class LinearModel:
    """F(u) = A u + c, memoryless; G solves it by least squares. ``offset`` is its error."""

    window = 3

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
