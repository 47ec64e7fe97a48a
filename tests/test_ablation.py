"""Offline evaluation on the simulated arm, the baselines, and the ablation command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from softarm_ik.control.trajectories import Workspace, trajectory_targets
from softarm_ik.data.dataset import from_simulation
from softarm_ik.data.windows import frames_from_datasets
from softarm_ik.evaluation import ablation, evaluate
from softarm_ik.learn.baselines import ConstantCurvatureModel, MemorylessModel, MlpModel
from softarm_ik.learn.train import TrainConfig, save, train
from softarm_sim import SimulatedArm, SimulatorConfig

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def frames():
    dataset = from_simulation(n_frames=600, seed=2)
    return frames_from_datasets([dataset], ["sim"], arm=dataset.arm_config, val_fraction=0.15)


@pytest.fixture(scope="module")
def workspace(frames) -> Workspace:
    return Workspace.from_positions(frames.p_m[frames.usable & frames.train])


class Vent(MemorylessModel):
    """Always 0 kPa: the tip stays where the vented arm rests."""

    def tip(self, pressures_kpa):
        return np.zeros((len(pressures_kpa), 3))

    def solve(self, targets_m):
        return np.zeros((len(targets_m), 6))


def test_tracking_error_is_distance_from_target_to_the_tip(workspace) -> None:
    config = SimulatorConfig.default()
    run = evaluate.track_trajectory(
        Vent(250.0), workspace, config, "circle", arm_seed=2, n_steps=8
    )
    assert run.target_m.shape == (8, 3) and len(run.time_s) == 8
    assert np.allclose(np.diff(run.time_s), 3.0)  # one command per 3 s of arm time
    rest = SimulatedArm(config, seed=2).tip_position_m[0]
    _, targets = trajectory_targets("circle", workspace, 8, 0.6)
    expected = np.linalg.norm(targets - rest, axis=1) * 1000.0
    ok = np.isfinite(run.measured_m).all(axis=1)
    assert np.allclose(run.errors_mm, expected[ok], atol=2.0)  # mocap noise is sub-mm
    summary = evaluate.summarize([run])
    assert summary["overall"]["max_mm"] == pytest.approx(run.errors_mm.max())


def test_constant_curvature_baseline_fits_and_inverts(frames, workspace) -> None:
    arm = SimulatorConfig.default().record(0)
    cc = ConstantCurvatureModel.fit(frames, arm)
    val = frames.usable & ~frames.train
    error_mm = np.linalg.norm(cc.tip(frames.u_kpa[val]) - frames.p_m[val], axis=1) * 1000
    vent = Vent(250.0)
    assert error_mm.mean() < 60.0
    target = cc.tip(frames.u_kpa[np.flatnonzero(val)[:1]])[0]  # on the CC model's surface
    u = cc.inverse(target, None, None)
    assert u.shape == (6,) and (u >= 0).all() and (u <= 250).all()
    assert np.linalg.norm(cc.tip(u[None])[0] - target) < 2e-3  # its own model reached
    config = SimulatorConfig.default()
    cc_run = evaluate.track_trajectory(cc, workspace, config, "star", arm_seed=2, n_steps=10)
    vent_run = evaluate.track_trajectory(vent, workspace, config, "star", arm_seed=2, n_steps=10)
    assert cc_run.errors_mm.mean() < 0.7 * vent_run.errors_mm.mean()


def test_mlp_baseline_is_memoryless_and_bounded(frames) -> None:
    mlp = MlpModel.fit(frames, 250.0, seed=0, epochs=3)
    target = frames.p_m[np.flatnonzero(frames.usable)[:5]]
    u = mlp.inverse(target, np.zeros((3, 6)), np.zeros((3, 3)))
    again = mlp.inverse(target, np.full((3, 6), 100.0), np.ones((3, 3)))
    assert u.shape == (5, 6) and np.array_equal(u, again)
    assert (u >= 0).all() and (u <= 250).all()


def test_evaluate_command_reports_each_trajectory(tmp_path: Path, capsys) -> None:
    dataset = from_simulation(n_frames=300, seed=4)
    trained = train(
        [dataset],
        ["sim"],
        TrainConfig(epochs=1, min_train_windows=32),
        dataset.arm_config,
        log=lambda _: None,
    )
    model = save(trained, tmp_path / "m.npz")
    out = tmp_path / "summary.json"
    code = evaluate.main(
        [str(model), "--trajectories", "circle", "figure8", "--steps", "6", "--json", str(out)]
    )
    assert code == 0
    summary = json.loads(out.read_text())
    assert [row["trajectory"] for row in summary["trajectories"]] == ["circle", "figure8"]
    means = [row["mean_mm"] * (row["steps"] - row["missing"]) for row in summary["trajectories"]]
    scored = summary["overall"]["steps"] - summary["overall"]["missing"]
    assert summary["overall"]["mean_mm"] == pytest.approx(sum(means) / scored)
    assert "| overall |" in capsys.readouterr().out
    other = tmp_path / "arm.yaml"
    other.write_text(
        yaml.safe_dump(
            SimulatorConfig.default().arm.replace(segment_lengths_m=(0.2, 0.2)).to_dict()
        )
    )
    assert evaluate.main([str(model), "--arm", str(other), "--steps", "4"]) == 2
    assert "trained on arm" in capsys.readouterr().err


def test_ablation_command_end_to_end(tmp_path: Path) -> None:
    report, raw = tmp_path / "ablation.md", tmp_path / "ablation.json"
    code = ablation.main(
        [
            "-o", str(report), "--json", str(raw), "--frames", "300",
            "--seeds", "0", "1", "2", "--epochs", "1", "--steps", "5",
            "--trajectories", "circle", "u_shape",
        ]
    )  # fmt: skip
    assert code == 0
    table = report.read_text()
    rows = [line for line in table.splitlines() if line.startswith("| ") and "---" not in line]
    assert [row.split("|")[1].strip() for row in rows[1:]] == list(ablation.METHODS)
    results = json.loads(raw.read_text())["results"]
    for method in ablation.METHODS:
        expected = 1 if method == ablation.CC else 3
        assert len(results[method]) == expected
        for run in results[method]:
            assert np.isfinite(run["overall"]["mean_mm"]) and run["overall"]["mean_mm"] > 0
    assert "±" in rows[1]  # learned methods show the spread over seeds
