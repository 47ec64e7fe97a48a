"""Training: each loss set fits a small campaign, seeds repeat, windows respect boundaries."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from softarm_common.arm import ArmDescription
from softarm_ik.control import runtime
from softarm_ik.data.dataset import Dataset, DatasetError, from_simulation
from softarm_ik.data.windows import frames_from_datasets, window_targets
from softarm_ik.learn.models import state_arrays
from softarm_ik.learn.train import TrainConfig, main, select_epoch, stopping_value, train
from softarm_sim import SimulatorConfig

torch.set_num_threads(1)
QUIET = {"log": lambda _: None}


@pytest.fixture(scope="module")
def campaign() -> Dataset:
    return from_simulation(n_frames=400, seed=5)


@pytest.fixture(scope="module")
def arm() -> dict:
    return SimulatorConfig.default().record(5)


def _weights(trained) -> dict[str, np.ndarray]:
    return {**state_arrays(trained.forward, "f"), **state_arrays(trained.inverse, "g")}


@pytest.mark.parametrize("losses", ["f+i", "f+i+c", "f+c"])
def test_each_loss_set_fits_a_small_campaign(campaign, arm, losses: str) -> None:
    config = TrainConfig(
        losses=losses, epochs=20, patience=20, learning_rate=5e-3, min_train_windows=32
    )
    trained = train([campaign], ["sim"], config, arm, **QUIET)
    start = trained.metrics["initial_validation"]
    best = trained.metrics["validation"]
    assert best["loss"] < 0.3 * start["loss"], (losses, start["loss"], best["loss"])
    assert best["forward"] < 0.3 * start["forward"]
    if "c" in losses:
        assert best["consistency"] < 0.3 * start["consistency"]
    else:
        assert best["inverse"] < start["inverse"]


def test_same_seed_same_weights_other_seed_differs(campaign, arm) -> None:
    config = TrainConfig(epochs=2, seed=7, min_train_windows=32)
    a = _weights(train([campaign], ["sim"], config, arm, **QUIET))
    b = _weights(train([campaign], ["sim"], config, arm, **QUIET))
    assert a.keys() == b.keys()
    assert all(np.array_equal(a[k], b[k]) for k in a)
    c = _weights(train([campaign], ["sim"], TrainConfig(epochs=2, seed=8), arm, **QUIET))
    assert any(not np.array_equal(a[k], c[k]) for k in a)


def test_windows_never_cross_episodes_invalid_frames_or_the_split(campaign) -> None:
    data = campaign.select(np.arange(200))
    data.valid[50] = False
    data.tip_position_m[50] = np.nan  # a mocap dropout
    data.episode[120:] = 1
    frames = frames_from_datasets([data], ["d"], arm=None, val_fraction=0.2, split="time")
    assert frames.train[:160].all() and not frames.train[160:].any()  # one contiguous block
    for train_part in (True, False):
        targets = window_targets(frames, 3, 2, train=train_part)
        assert len(targets)
        for t in targets:
            rows = np.arange(t - 3, t + 2)
            assert 50 not in rows
            assert len(set(data.episode[rows])) == 1
            assert len(set(frames.train[rows])) == 1
    # Windows are cut right up to each boundary: t-3 = 51 is the first after the dropout.
    assert 54 in window_targets(frames, 3, 1, train=True)
    assert 53 not in window_targets(frames, 3, 1, train=True)


def test_split_by_episode_keeps_whole_episodes(campaign) -> None:
    data = campaign.select(np.arange(300))
    data.episode[:] = np.repeat(np.arange(6), 50)
    frames = frames_from_datasets([data], ["d"], arm=None, val_fraction=0.15)
    assert "episode" in frames.split
    assert not frames.train[250:].any() and frames.train[:250].all()


def test_bad_input_is_a_clear_error(campaign, arm) -> None:
    config = TrainConfig(epochs=1)
    broken = campaign.select(np.arange(400))
    broken.commanded_kpa[17, 2] = np.nan
    with pytest.raises(DatasetError, match=r"NaN or infinite commanded_kpa.*row 17"):
        train([broken], ["broken"], config, arm, **QUIET)
    broken = campaign.select(np.arange(400))
    broken.tip_position_m[9] = np.nan
    broken.valid[9] = True
    with pytest.raises(DatasetError, match="marked valid but have a NaN"):
        train([broken], ["broken"], config, arm, **QUIET)
    with pytest.raises(DatasetError, match="too few frames"):
        train([campaign.select(np.arange(40))], ["short"], config, arm, **QUIET)
    other = SimulatorConfig.default().replace(saturation_kpa=160.0).record(5)
    with pytest.raises(
        DatasetError, match=r"sim was recorded on arm simulated .*differ in simulator saturation"
    ):
        train([campaign], ["sim"], config, other, **QUIET)


def test_command_line_writes_one_model_file_and_a_plot(campaign, tmp_path: Path, capsys) -> None:
    data = campaign.save(tmp_path / "campaign.npz")
    out = tmp_path / "model.npz"
    argv = [str(data), "-o", str(out), "--epochs", "4", "--losses", "f+i+c", "--quiet"]
    assert main([*argv, "--stopping", "common"]) == 0
    assert out.is_file() and out.with_suffix(".png").stat().st_size > 1000
    model = runtime.load(out)
    assert model.meta["training"]["losses"] == "f+i+c"
    assert model.meta["training"]["stopping"] == "common"  # the rule is in the record
    kept = model.meta["metrics"]["best_epoch"]
    assert kept == select_epoch(model.meta["history"], "common", 1e-4)
    assert model.meta["provenance"]["inputs"] == [str(data)]
    assert "wrote" in capsys.readouterr().out
    assert main([str(tmp_path / "none.npz"), "-o", str(out)]) == 2
    assert "no such dataset" in capsys.readouterr().err


def _epoch(epoch: int, loss: float, forward_mm: float, consistency_mm: float) -> dict:
    return {
        "epoch": epoch,
        "loss": loss,
        "forward_mean_mm": forward_mm,
        "consistency_mean_mm": consistency_mm,
    }


def test_the_common_stopping_rule_selects_on_f_and_f_of_g_millimetres() -> None:
    # The loss keeps falling while F + F(G) is lowest at epoch 2: the rules disagree.
    history = [
        _epoch(1, 1.00, 20.0, 15.0),
        _epoch(2, 0.80, 12.0, 9.0),
        _epoch(3, 0.70, 13.0, 11.0),
        _epoch(4, 0.69, 14.0, 12.0),
    ]
    assert select_epoch(history, "loss", 1e-4) == 4
    assert select_epoch(history, "common", 1e-4) == 2
    assert stopping_value(history[1], "common") == pytest.approx(21.0)
    # An improvement inside min_delta does not count; a never-finite figure keeps none.
    assert select_epoch(history, "loss", 0.05) == 3
    assert select_epoch([_epoch(1, float("nan"), 1.0, 1.0)], "loss", 1e-4) == 0
    with pytest.raises(DatasetError, match="--stopping"):
        TrainConfig(stopping="val")


def test_the_rate_decays_after_epochs_without_a_better_figure(campaign, arm) -> None:
    # At a rate of 1e-12 no epoch after the first improves the figure by min_delta: with
    # lr_patience 1 the rate halves after every second epoch without a better figure,
    # and patience 6 stops training six epochs after the best one.
    config = TrainConfig(
        epochs=10,
        patience=6,
        learning_rate=1e-12,
        lr_decay=0.5,
        lr_patience=1,
        min_train_windows=32,
    )
    trained = train([campaign], ["sim"], config, arm, **QUIET)
    rates = [row["learning_rate"] / 1e-12 for row in trained.history]
    assert rates == pytest.approx([1, 1, 1, 0.5, 0.5, 0.25, 0.25])
    assert trained.metrics["best_epoch"] == 1
    constant = TrainConfig(epochs=3, learning_rate=1e-12, lr_decay=1.0, min_train_windows=32)
    trained = train([campaign], ["sim"], constant, arm, **QUIET)
    assert [row["learning_rate"] for row in trained.history] == [1e-12] * 3
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(DatasetError, match="--lr-decay"):
            TrainConfig(lr_decay=bad)
    with pytest.raises(DatasetError, match="--lr-patience"):
        TrainConfig(lr_patience=0)


def _write_bag(path: Path, data: Dataset, arm_config: dict) -> None:
    """A recorder-like bag of a campaign: command at t, valve state and tip pose at t + 3 s."""
    from softarm_bag import BagWriter, TopicInfo, typestore
    from softarm_common.qos import qos_profile

    store = typestore()
    t = store.types
    writer = BagWriter(path, custom_data={"softarm_arm_config": json.dumps(arm_config)})
    kinds = {
        "pressure_command": "softarm_msgs/msg/PressureCommand",
        "valve_state": "softarm_msgs/msg/ValveState",
        "tip_pose": "geometry_msgs/msg/PoseStamped",
    }
    for topic, msgtype in kinds.items():
        writer.add_topic(TopicInfo(f"/softarm/{topic}", msgtype, [qos_profile()]))

    def put(topic: str, ns: int, **fields) -> None:
        stamp = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
        header = t["std_msgs/msg/Header"](stamp=stamp, frame_id="softarm_base")
        msg = t[kinds[topic]](header=header, **fields)
        writer.write(f"/softarm/{topic}", bytes(store.serialize_cdr(msg, kinds[topic])), ns, ns)

    for k in range(len(data)):
        start, end = (10 + 3 * k) * 10**9, (13 + 3 * k) * 10**9
        put("pressure_command", start, pressure_kpa=data.commanded_kpa[k])
        # Inside the settle window (the frame happened) and at the frame's end.
        for ns in (start + 2 * 10**9, end):
            put(
                "valve_state",
                ns,
                commanded_kpa=data.commanded_kpa[k],
                measured_kpa=data.measured_kpa[k],
                enabled=True,
                status=0,
                detail="",
            )
        if data.valid[k]:
            x, y, z = data.tip_position_m[k]
            qx, qy, qz, qw = data.tip_orientation_xyzw[k]
            pose = t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=x, y=y, z=z),
                orientation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
            )
            put("tip_pose", end, pose=pose)
    writer.close()


def test_command_line_trains_from_a_bag_and_refuses_another_arm(
    campaign, arm, tmp_path: Path, capsys
) -> None:
    bag = tmp_path / "campaign_bag"
    _write_bag(bag, campaign, arm)
    out = tmp_path / "from_bag.npz"
    assert main([str(bag), "-o", str(out), "--epochs", "1", "--quiet"]) == 0
    model = runtime.load(out)
    assert model.meta["provenance"]["datasets"][0]["source"] == "bags"
    assert model.meta["provenance"]["valid_frames"] == int(campaign.valid.sum())
    other = tmp_path / "other_bag"
    other_arm = SimulatorConfig.default().replace(name="other").record(5)
    _write_bag(other, campaign.select(np.arange(100)), other_arm)
    assert main([str(bag), str(other), "-o", str(tmp_path / "x.npz"), "--epochs", "1"]) == 2
    err = capsys.readouterr().err
    assert "other_bag was recorded on arm simulated 'other'" in err and "differ in name" in err
    # --arm only checks: the bags' own arm is the model's.
    arm_file = tmp_path / "arm.yaml"
    arm_file.write_text(yaml.safe_dump(ArmDescription.default().to_dict()))
    assert main([str(other), "-o", str(tmp_path / "x.npz"), "--arm", str(arm_file)]) == 2
    assert "records arm simulated 'other'" in capsys.readouterr().err


def test_every_training_option_says_what_it_means() -> None:
    """softarm_train --help: each TrainConfig field has a description and its default."""
    import argparse
    from dataclasses import fields

    from softarm_ik.learn.train import FIELD_HELP, TrainConfig, add_config_arguments

    assert set(FIELD_HELP) == {f.name for f in fields(TrainConfig)}
    parser = argparse.ArgumentParser()
    add_config_arguments(parser)
    text = " ".join(parser.format_help().split())  # argparse wraps its lines
    assert "lambda in L = L_forward + lambda * L_consistency (default: 1.0)" in text
