"""The input checks of softarm_dataset and softarm_train, and of model files, as functions."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_ik.control.modelfile import check_model, expected_shapes, read_model_file
from softarm_ik.data.checks import (
    DatasetError,
    check_frames,
    check_output,
    check_period,
    check_values,
    custom_json,
    reach_limit_m,
)
from softarm_ik.data.dataset import Dataset, from_simulation
from softarm_ik.learn.train import TrainConfig
from softarm_sim import SimulatorConfig


@pytest.fixture(scope="module")
def sim() -> Dataset:
    return from_simulation(n_frames=60, seed=4)


def test_simulated_data_passes_and_each_impossible_value_is_named(sim: Dataset) -> None:
    check_values(sim, "sim")
    for array, index, value, phrase in (
        ("commanded_kpa", (3, 0), -50.0, "commanded_kpa row 3"),
        ("commanded_kpa", (4, 5), 1e6, "commanded_kpa row 4"),
        ("measured_kpa", (6, 1), np.inf, "measured_kpa row 6"),
        ("time_s", 8, np.nan, "time_s row 8"),
    ):
        data = sim.select(np.arange(len(sim)))
        getattr(data, array)[index] = value
        with pytest.raises(DatasetError, match=phrase):
            check_values(data, "sim")
    data = sim.select(np.arange(len(sim)))
    data.valid[2], data.tip_position_m[2] = True, [0.0, 0.0, 1e200]
    with pytest.raises(DatasetError, match=r"tip_position_m row 2.*reach"):
        check_values(data, "sim")
    # A measured NaN is no reading, and an invalid frame's pose is not looked at.
    data = sim.select(np.arange(len(sim)))
    data.measured_kpa[1] = np.nan
    data.valid[5], data.tip_position_m[5] = False, [9.0, 9.0, 9.0]
    check_values(data, "sim")
    data.valid[:] = False
    with pytest.raises(DatasetError, match="none valid"):
        check_frames(data, "sim")


def test_reach_follows_the_arm_record() -> None:
    arm = SimulatorConfig.default().record(0)
    assert reach_limit_m(arm) == pytest.approx(2.0 * 2 * (0.15 + 0.02))
    assert reach_limit_m({}) == pytest.approx(1.0)


def test_paths_periods_and_custom_data(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "d.npz").write_bytes(b"")
    with pytest.raises(DatasetError, match="also an input"):
        check_output(tmp_path / "x" / ".." / "d.npz", [tmp_path / "d.npz"])
    with pytest.raises(DatasetError, match="inside the input"):
        check_output(tmp_path / "bag" / "d.npz", [tmp_path / "bag"])
    assert check_output(tmp_path / "e.npz", [tmp_path / "d.npz", tmp_path / "bag"])
    assert check_period(None) is None and check_period(3) == 3.0
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(DatasetError, match="--period-s"):
            check_period(bad)
    assert custom_json({"k": '{"a": 1}'}, "k", "bag") == {"a": 1}
    assert custom_json({}, "k", "bag") == {}
    with pytest.raises(DatasetError, match="bag: custom_data k is not JSON"):
        custom_json({"k": "{oops"}, "k", "bag")
    with pytest.raises(DatasetError, match="not a JSON object"):
        custom_json({"k": "[1]"}, "k", "bag")


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("learning_rate", float("nan")),
        ("learning_rate", 0.0),
        ("batch_size", 0),
        ("epochs", 0),
        ("hidden", -1),
        ("grad_clip", float("inf")),
        ("consistency_weight", -1.0),
        ("val_fraction", float("nan")),
        ("forward_output", "tanh"),
    ],
)
def test_training_options_out_of_range_are_refused(field: str, value: object) -> None:
    with pytest.raises(DatasetError, match="--" + field.replace("_", "-")):
        TrainConfig(**{field: value})


def _fake_model() -> tuple[dict[str, np.ndarray], dict]:
    networks = {"window": 3, "hidden": 4, "layers": 2, "fc": 4, "forward_output": "sigmoid"}
    arrays = {k: np.full(shape, 0.1) for k, shape in expected_shapes(networks).items()}
    meta = {
        "format": "softarm-dual-lstm/1",
        "networks": networks,
        "normalization": {
            "u_mean_kpa": [100.0] * 6,
            "u_std_kpa": [50.0] * 6,
            "p_mean_m": [0.0, 0.0, 0.3],
            "p_std_m": [0.05] * 3,
        },
        "arm_config": SimulatorConfig.default().record(0),
        "fingerprint": SimulatorConfig.default().fingerprint(0),
    }
    return arrays, meta


def test_a_model_is_checked_whole(tmp_path: Path) -> None:
    arrays, meta = _fake_model()
    check_model(arrays, meta, tmp_path / "m.npz")
    cases = [
        (lambda a, m: a.pop("inverse/prior.bias"), "lacks the array inverse/prior.bias"),
        (lambda a, m: a.__setitem__("forward/out.weight", np.zeros((2, 4))), "shape (2, 4)"),
        (lambda a, m: a["forward/fc.bias"].__setitem__(0, np.nan), "not finite"),
        (lambda a, m: m["networks"].__setitem__("layers", 0), "networks.layers"),
        (lambda a, m: m["normalization"].__setitem__("u_std_kpa", [0.0] * 6), "above 0"),
        (lambda a, m: m["normalization"].__setitem__("p_mean_m", [1.0]), "3 finite numbers"),
        (lambda a, m: m.pop("arm_config"), "arm_config"),
        (
            lambda a, m: m.__setitem__(
                "pressure_span", {"mean_kpa": [0.0] * 6, "basis": [[2.0] * 6]}
            ),
            "m.npz: pressure_span.basis must be at most 6 orthonormal rows",
        ),
    ]
    for change, phrase in cases:
        arrays, meta = _fake_model()
        change(arrays, meta)
        with pytest.raises(ConfigError, match=phrase.replace("(", r"\(").replace(")", r"\)")):
            check_model(arrays, meta, tmp_path / "m.npz")
    arrays, meta = _fake_model()
    path = tmp_path / "m.npz"
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)
    read_model_file(path)
    np.savez(path, meta=np.array("[1, 2]"), **arrays)
    with pytest.raises(ConfigError, match="not an object"):
        read_model_file(path)
    path.write_bytes(b"")
    with pytest.raises(ConfigError, match=r"empty \(0 bytes\)"):
        read_model_file(path)
