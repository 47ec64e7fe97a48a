"""Offline evaluation on the simulated arm, the baselines, and the ablation command.

The orderings the docs claim (every LSTM loss set beats the memoryless MLP; closed loop's
maximum error is no larger than open loop's for f+c) are a reduced ablation, slow, run
with SOFTARM_SLOW_ORDERING=1; docs/results/ablation.md quotes its figures.
"""

from __future__ import annotations

import json
import os
import time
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
from softarm_ik.learn.losses import LOSS_SETS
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


def test_ablation_trains_on_campaign_arms_and_tracks_on_a_held_out_arm(tmp_path: Path) -> None:
    report, raw = tmp_path / "ablation.md", tmp_path / "ablation.json"
    long_arm = Path(__file__).parents[1] / "src/softarm_sim/config/sim_arm_long.yaml"
    code = ablation.main(
        [
            "-o", str(report), "--json", str(raw), "--frames", "300", "--arm", str(long_arm),
            "--campaign-seeds", "3", "4", "--seeds", "0", "1", "--test-arm-seed", "7",
            "--epochs", "1", "--steps", "5", "--trajectories", "circle", "u_shape",
            "--min-train-windows", "32", "--noise-kpa", "7.5",
        ]
    )  # fmt: skip
    assert code == 0
    table = report.read_text()
    assert "(collection mode duplicate, noise 7.5 kPa)" in table
    rows = [line for line in table.splitlines() if line.startswith("| ") and "---" not in line]
    expected = [f"{m} | {s}" for s in ("loss", "common") for m in LOSS_SETS]
    expected += [f"{ablation.CC} | -", f"{ablation.MLP} | -"]
    assert ["|".join(row.split("|")[1:3]).strip() for row in rows[1:]] == expected
    config = SimulatorConfig.load(long_arm)
    for seed in (3, 4, 7):  # every arm instance named with its seed and fingerprint
        assert f"seed {seed} ({config.fingerprint(seed)}" in table
    data = json.loads(raw.read_text())
    # Each campaign's dataset says it was collected with the noise asked for.
    assert [c["collection"]["noise_kpa"] for c in data["setup"]["campaigns"]] == [7.5, 7.5]
    runs = data["runs"]
    assert len(runs) == 2 * (1 + 2 * (2 * 3 + 1))  # campaigns x (CC + seeds x (6 LSTM + MLP))
    for run in runs:
        assert run["trained_on"] == config.fingerprint(run["campaign_seed"])
        assert run["tested_on"] == config.fingerprint(7) != run["trained_on"]
    assert {(r["campaign_seed"], r["seed"]) for r in runs if r["method"] == "f+c"} == {
        (3, 0), (3, 1), (4, 0), (4, 1)
    }  # fmt: skip
    # The JSON's rows are the table's: f+c under the loss rule, pooled over its 4 runs.
    fc = next(r for r in data["rows"] if (r["method"], r["stopping"]) == ("f+c", "loss"))
    pooled = np.concatenate(
        [
            np.concatenate(list(r["errors_mm"].values()))
            for r in runs
            if (r["method"], r["stopping"]) == ("f+c", "loss")
        ]
    )
    assert fc["runs"] == 4 and fc["mean_mm"] == pytest.approx(pooled.mean())
    assert (
        f"| f+c | loss | {pooled.mean():.2f} | {pooled.std():.2f} | {pooled.max():.2f} |" in table
    )


def test_ablation_refuses_to_test_on_a_campaign_arm(tmp_path: Path, capsys) -> None:
    argv = ["-o", str(tmp_path / "a.md"), "--campaign-seeds", "0", "1", "--test-arm-seed", "1"]
    assert ablation.main(argv) == 2
    error = capsys.readouterr().err
    assert "--test-arm-seed 1 is also a campaign seed" in error and "outside" in error
    assert not (tmp_path / "a.md").exists()
    with pytest.raises(ablation.AblationError, match="repeated"):
        ablation.check_seeds([0, 0], [1], 100)


def _run(campaign: int, seed: int | None, errors: list[float]) -> dict:
    return {
        "campaign_seed": campaign,
        "seed": seed,
        "errors_mm": {"circle": errors[:2], "star": errors[2:]},
        "missing": 0,
        "train_seconds": 1.0,
    }


def test_aggregate_pools_the_steps_and_spreads_over_campaigns_and_seeds() -> None:
    runs = [
        _run(0, 0, [1.0, 1.0, 1.0, 1.0]),
        _run(0, 1, [3.0, 3.0, 3.0, 3.0]),
        _run(1, 0, [5.0, 5.0, 5.0, 5.0]),
        _run(1, 1, [11.0, 11.0, 11.0, 11.0]),
    ]
    row = ablation.aggregate(runs, ["circle", "star"])
    assert row["mean_mm"] == pytest.approx(5.0) and row["max_mm"] == 11.0
    # Every run is constant, so a mean of per-run stds would be 0: the pooled one is not.
    assert row["std_mm"] == pytest.approx(np.std([1, 3, 5, 11]))
    assert row["campaign_std_mm"] == pytest.approx(np.std([2.0, 8.0], ddof=1))  # per campaign
    assert row["seed_std_mm"] == pytest.approx(np.std([3.0, 7.0], ddof=1))  # per seed
    assert row["trajectory_mean_mm"] == {"circle": 5.0, "star": 5.0}
    unseeded = ablation.aggregate([_run(0, None, [1.0] * 4), _run(1, None, [2.0] * 4)], ["star"])
    assert np.isnan(unseeded["seed_std_mm"]) and unseeded["campaign_std_mm"] > 0


@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.skipif(
    not os.environ.get("SOFTARM_SLOW_ORDERING"), reason="set SOFTARM_SLOW_ORDERING=1 (minutes)"
)
def test_the_claimed_orderings_hold_on_a_held_out_arm() -> None:
    started = time.monotonic()
    report = ablation.run_ablation(
        n_frames=3000,
        campaign_seeds=(0, 1),
        seeds=(0, 1),
        test_arm_seed=100,
        loops=("open", "closed"),
        log=lambda _: None,
    )
    report["rows"] = ablation.rows(report)
    print(ablation.format_table(report))
    print(f"reduced ablation: {time.monotonic() - started:.0f} s wall")
    row = {(r["method"], r["stopping"], r["loop"]): r for r in report["rows"]}
    mlp = row[(ablation.MLP, None, "open")]["mean_mm"]
    broken = []  # every ordering that fails, not only the first
    for stopping in report["setup"]["stoppings"]:
        for losses in LOSS_SETS:
            lstm = row[(losses, stopping, "open")]["mean_mm"]
            if not lstm < mlp:
                broken.append(f"{losses} ({stopping}) mean {lstm:.2f} mm >= the MLP's {mlp:.2f}")
        closed = row[("f+c", stopping, "closed")]["max_mm"]
        opened = row[("f+c", stopping, "open")]["max_mm"]
        if not closed <= opened:
            broken.append(f"f+c ({stopping}) max: closed {closed:.2f} mm > open {opened:.2f}")
    assert not broken, "; ".join(broken)


def test_worst_steps_count_first_steps_and_closed_loop_runs_above_open() -> None:
    def run(loop: str, seed: int, circle: list[float], star: list[float]) -> dict:
        errors = {"circle": circle, "star": star}
        return {"method": "f+c", "stopping": "loss", "campaign_seed": 0, "seed": seed,
                "loop": loop, "errors_mm": errors}  # fmt: skip

    runs = [
        run("open", 0, [5.0, 9.0], [4.0, 6.0]),
        run("closed", 0, [1.0, 10.0], [5.0, 2.0]),  # circle above open's 9; star's first worst
        run("closed", 1, [1.0, 2.0], [1.0, 2.0]),  # no open run of this model: not paired
    ]
    closed = [r for r in runs if r["loop"] == "closed"]
    counts = ablation.worst_steps(closed, runs, ["circle", "star"])
    assert counts == {"trajectory_runs": 4, "first_worst": 1, "paired": 2, "worse_than_open": 1}
    opened = ablation.worst_steps(runs[:1], runs, ["circle", "star"])
    assert opened["paired"] == 0 and opened["first_worst"] == 0
