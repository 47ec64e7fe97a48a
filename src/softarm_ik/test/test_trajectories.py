"""Planar paths and the workspace mapping, without ROS."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_ik.control.trajectories import (
    TRAJECTORY_NAMES,
    Workspace,
    load_planar_path,
    planar_path,
    trajectory_targets,
)


def bowl(n: int = 2000, seed: int = 0) -> np.ndarray:
    """Tip positions on a tilted paraboloid cap, like a bending arm's."""
    rng = np.random.default_rng(seed)
    radius = 0.08 * np.sqrt(rng.uniform(0, 1, n))
    angle = rng.uniform(0, 2 * np.pi, n)
    x, y = radius * np.cos(angle), radius * np.sin(angle)
    z = 0.30 - 4.0 * (x**2 + y**2)
    return np.column_stack([x, y + 0.02, z]) + rng.normal(0, 2e-4, (n, 3))


@pytest.mark.parametrize("name", TRAJECTORY_NAMES)
def test_paths_fill_the_unit_square_evenly(name: str) -> None:
    path = planar_path(name, 40)
    assert path.shape == (40, 2)
    assert np.isclose(np.abs(path).max(), 1.0)
    spacing = np.linalg.norm(np.diff(path, axis=0), axis=1)
    # Even spacing along the length (a star's corners cut a little).
    assert spacing.max() < 1.6 * np.median(spacing)


def test_circle_is_a_circle_and_star_has_five_points() -> None:
    circle = planar_path("circle", 36)
    assert np.allclose(np.linalg.norm(circle, axis=1), 1.0, atol=1e-9)
    star = planar_path("star", 200)
    radius = np.linalg.norm(star - star.mean(axis=0), axis=1)
    peaks = (radius > np.roll(radius, 1)) & (radius >= np.roll(radius, -1)) & (radius > 0.8)
    assert peaks.sum() == 5


def test_unknown_name_and_bad_file_are_clear_errors(tmp_path) -> None:
    with pytest.raises(ConfigError, match="unknown trajectory 'spiral'"):
        planar_path("spiral")
    bad = tmp_path / "path.txt"
    bad.write_text("0 0\n1 one\n")
    with pytest.raises(ConfigError, match=r"path.txt:2: expected two numbers"):
        load_planar_path(bad)
    with pytest.raises(ConfigError, match="does not exist"):
        load_planar_path(tmp_path / "missing.txt")


def test_path_file_keeps_aspect_and_resamples(tmp_path) -> None:
    file = tmp_path / "l.csv"
    file.write_text("# an L, in mm\n0,0\n0,20\n10,20\n")
    path = load_planar_path(file, n_steps=7)
    assert path.shape == (7, 2)
    assert np.isclose(np.ptp(path[:, 1]), 2.0) and np.isclose(np.ptp(path[:, 0]), 1.0)


def test_mapped_paths_lie_on_the_covered_sheet() -> None:
    points = bowl()
    workspace = Workspace.from_positions(points)
    assert abs(abs(workspace.axes[2] @ [0, 0, 1]) - 1) < 0.05  # the bowl's normal is z
    for name in TRAJECTORY_NAMES:
        _, targets = trajectory_targets(name, workspace, 40, fill=0.6)
        # Every target lies on the sheet the data came from (the arm has been there) ...
        x, y, z = targets.T
        assert np.abs(z - (0.30 - 4.0 * (x**2 + (y - 0.02) ** 2))).max() < 1e-3, name
        assert np.hypot(x, y - 0.02).max() < 0.08, name
        # ... and on the fitted surface, so inside the workspace.
        for target in targets:
            _, inside = workspace.project(target)
            assert inside, (name, target)
    circle = workspace.map_path(planar_path("circle", 24))
    radius = np.linalg.norm((circle - circle.mean(axis=0)) @ workspace.axes[:2].T, axis=1)
    assert np.allclose(radius, radius.mean(), rtol=1e-6)  # the aspect ratio is kept


def test_project_pulls_outside_targets_onto_the_edge() -> None:
    workspace = Workspace.from_positions(bowl())
    far = workspace.center_m + 0.5 * workspace.axes[0]
    projected, inside = workspace.project(far)
    assert not inside
    local = (projected - workspace.center_m) @ workspace.axes.T
    assert np.isclose(np.hypot(*(local[:2] / workspace.half_extent_m)), 1.0)
    above = workspace.center_m + 0.05 * workspace.axes[2]
    projected, inside = workspace.project(above)
    assert not inside
    assert np.linalg.norm(projected - above) > 0.04


def test_workspace_round_trips_and_rejects_degenerate_data() -> None:
    workspace = Workspace.from_positions(bowl())
    again = Workspace.from_dict(workspace.to_dict())
    target = workspace.map_path(planar_path("figure8", 10))
    assert np.allclose(again.map_path(planar_path("figure8", 10)), target)
    line = np.column_stack([np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)])
    with pytest.raises(ConfigError, match="two directions"):
        Workspace.from_positions(line)
    with pytest.raises(ConfigError, match="at least"):
        Workspace.from_positions(np.zeros((3, 3)))
