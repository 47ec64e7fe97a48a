"""Plan: a trajectory mapped into the workspace after its lead-in, or the live target."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_ik.control.plan import FOLLOW, PATH_FILE, Plan
from softarm_ik.control.trajectories import LEAD_IN, Workspace, trajectory_targets


def workspace() -> Workspace:
    """A tilted bowl of tip positions, like a bending arm's."""
    rng = np.random.default_rng(0)
    radius = 0.08 * np.sqrt(rng.uniform(0, 1, 2000))
    angle = rng.uniform(0, 2 * np.pi, 2000)
    x, y = radius * np.cos(angle), radius * np.sin(angle)
    return Workspace.from_positions(np.column_stack([x, y + 0.02, 0.30 - 4.0 * (x**2 + y**2)]))


def test_a_named_trajectory_starts_with_the_lead_in_at_its_first_point() -> None:
    space = workspace()
    plan = Plan.build("circle", space, n_steps=8, lead_in_steps=2)
    _, mapped = trajectory_targets("circle", space, 8, 0.6)
    assert plan.length == 10 and not plan.follows_target and plan.ready
    labels = [plan.at(k)[0] for k in range(10)]
    assert labels == [LEAD_IN, LEAD_IN] + ["circle"] * 8
    assert np.array_equal(plan.at(0)[1], mapped[0]) and np.array_equal(plan.at(1)[1], mapped[0])
    assert np.array_equal(np.array(plan.targets()[2:]), mapped)
    assert plan.describe() == "trajectory circle (10 steps)"


def test_the_mapped_path_lies_in_the_workspace_and_keeps_to_the_fill() -> None:
    space = workspace()
    plan = Plan.build("star", space, n_steps=20, fill=0.5, lead_in_steps=0)
    for target in plan.targets():
        projected, inside = space.project(target)
        assert inside and np.allclose(projected, target)
        local = (target - space.center_m) @ space.axes.T
        assert np.all(np.abs(local[:2]) <= 0.5 * space.half_extent_m.min() + 1e-12)


def test_loops_repeat_the_path_after_one_lead_in() -> None:
    plan = Plan.build("u_shape", workspace(), n_steps=5, loops=3, lead_in_steps=1)
    targets = np.array(plan.targets())
    assert plan.length == 1 + 15
    assert np.array_equal(targets[1:6], targets[6:11])
    assert np.array_equal(targets[1:6], targets[11:16])


def test_a_path_file_is_labelled_path_file(tmp_path) -> None:
    file = tmp_path / "zigzag.txt"
    file.write_text("0 0\n1 1\n2 0\n3 1\n")
    plan = Plan.build(str(file), workspace(), n_steps=6, lead_in_steps=0)
    assert {plan.at(k)[0] for k in range(6)} == {PATH_FILE}


def test_following_waits_for_a_target_then_aims_at_the_latest() -> None:
    plan = Plan.build("", workspace())
    assert plan.follows_target and plan.length is None and not plan.ready
    assert plan.targets() == [] and plan.describe() == "the target topic"
    with pytest.raises(ConfigError, match="no target"):
        plan.at(0)
    assert plan.set_target(np.array([0.0, 0.0, 0.3]))
    assert plan.set_target(np.array([0.01, 0.0, 0.3]))
    label, target = plan.at(123)
    assert label == FOLLOW and target.tolist() == [0.01, 0.0, 0.3]


def test_a_running_trajectory_ignores_targets() -> None:
    plan = Plan.build("circle", workspace(), n_steps=4, lead_in_steps=0)
    first = plan.at(0)[1].copy()
    assert not plan.set_target(np.zeros(3))
    assert np.array_equal(plan.at(0)[1], first)
    with pytest.raises(IndexError, match="outside the plan's 4 steps"):
        plan.at(4)


def test_bad_plans_are_refused() -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        Plan.build("spiral.txt", workspace())
    with pytest.raises(ConfigError, match="loops"):
        Plan.build("circle", workspace(), loops=0)
