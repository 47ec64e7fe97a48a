"""Datasets: validation, save and load, concat, summary."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_ik.dataset import Dataset, DatasetError


def make(n: int, episode: int = 0, fingerprint: str = "abc") -> Dataset:
    rng = np.random.default_rng(n)
    return Dataset(
        time_s=np.arange(n) * 3.0 + 1.0,
        commanded_kpa=rng.uniform(0, 250, (n, 6)),
        measured_kpa=rng.uniform(0, 250, (n, 6)),
        tip_position_m=rng.normal(0, 0.1, (n, 3)),
        tip_orientation_xyzw=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        valid=rng.uniform(size=n) > 0.1,
        episode=np.full(n, episode),
        provenance={"bags": ["x"]},
        arm_config={"fingerprint": fingerprint, "segment_length_m": 0.2},
    )


def test_save_and_load_round_trip(tmp_path) -> None:
    data = make(50)
    path = data.save(tmp_path / "d")
    assert path.name == "d.npz"
    back = Dataset.load(path)
    for name in ("time_s", "commanded_kpa", "measured_kpa", "tip_position_m", "valid"):
        assert np.array_equal(getattr(back, name), getattr(data, name))
    assert back.provenance == data.provenance and back.arm_config == data.arm_config


def test_concat_keeps_episodes_apart_and_refuses_other_arms() -> None:
    joined = Dataset.concat([make(10, 0), make(5, 0), make(7, 4)])
    assert len(joined) == 22 and joined.n_episodes == 3
    assert list(np.unique(joined.episode)) == [0, 1, 2]
    assert [len(e) for e in joined.episodes()] == [10, 5, 7]
    with pytest.raises(DatasetError, match="different arms"):
        Dataset.concat([make(3), make(3, fingerprint="other")])


def test_bad_shapes_and_files_are_clear_errors(tmp_path) -> None:
    with pytest.raises(DatasetError, match="commanded_kpa"):
        Dataset(**{**make(4).__dict__, "commanded_kpa": np.zeros((4, 5))})
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match=r"bad\.npz"):
        Dataset.load(bad)


def test_summary_reports_frames_valid_and_tip_range_in_mm() -> None:
    data = make(20)
    text = data.summary()
    assert f"frames 20, valid {int(data.valid.sum())}, episodes 1" in text
    lo = data.tip_position_m[data.valid][:, 0].min() * 1000
    assert f"x {lo:.1f}" in text


def test_from_simulation_makes_one_episode_with_the_arm_fingerprint() -> None:
    from softarm_driver.sim import ArmConfig
    from softarm_ik.dataset import from_simulation

    data = from_simulation(None, 40, seed=2)
    assert len(data) == 40 and data.n_episodes == 1
    assert data.fingerprint == ArmConfig.default().fingerprint()
    assert np.isnan(data.tip_position_m[~data.valid]).all()
    assert np.isfinite(data.tip_position_m[data.valid]).all()
    assert data.provenance["collection"]["seed"] == 2
