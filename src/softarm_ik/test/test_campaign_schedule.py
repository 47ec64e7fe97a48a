"""The collection protocol: fixed sums, modes, interpolation, noise, clipping, resuming."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_ik.data.campaign import CollectionConfig, Schedule


def test_targets_have_the_fixed_sum_and_duplicate_both_segments() -> None:
    schedule = Schedule(CollectionConfig(total_kpa=240.0, noise_kpa=0.0), seed=3)
    for j in range(50):
        target = schedule.target(j)
        assert target.shape == (6,)
        assert np.all(target >= 0.0)
        assert target[:3].sum() == pytest.approx(240.0)
        assert np.array_equal(target[:3], target[3:])
    # Random: different targets differ.
    assert not np.allclose(schedule.target(0), schedule.target(1))


def test_mirrored_and_independent_modes() -> None:
    mirrored = Schedule(CollectionConfig(total_kpa=200.0, mode="mirrored", noise_kpa=0.0), 1)
    t = mirrored.target(5)
    assert t[3:].sum() == pytest.approx(200.0)
    assert np.allclose(t[3:], (200.0 - t[:3]) / 2)
    # Opposite bending: the differential parts point opposite ways.
    d1, d2 = t[:3] - t[:3].mean(), t[3:] - t[3:].mean()
    assert np.dot(d1, d2) < 0
    independent = Schedule(CollectionConfig(total_kpa=200.0, mode="independent"), 1)
    t = independent.target(5)
    assert t[3:].sum() == pytest.approx(200.0)
    assert not np.allclose(t[:3], t[3:])


def test_frames_interpolate_linearly_between_targets() -> None:
    config = CollectionConfig(total_kpa=250.0, noise_kpa=0.0, interp_frames=3)
    schedule = Schedule(config, seed=9)
    a, b = schedule.target(2), schedule.target(3)
    frames = schedule.frames(8, 13)
    expected = [a, 0.75 * a + 0.25 * b, 0.5 * a + 0.5 * b, 0.25 * a + 0.75 * b, b]
    assert np.allclose(frames, expected)


def test_noise_is_zero_mean_with_the_given_spread_and_clipped() -> None:
    config = CollectionConfig(total_kpa=300.0, noise_kpa=4.0, max_pressure_kpa=120.0)
    schedule = Schedule(config, seed=2)
    quiet = Schedule(CollectionConfig(total_kpa=300.0, noise_kpa=0.0, max_pressure_kpa=120.0), 2)
    noisy, clean = schedule.frames(0, 3000), quiet.frames(0, 3000)
    inside = (clean > 15.0) & (clean < 105.0)
    diff = (noisy - clean)[inside]
    assert abs(diff.mean()) < 0.2
    assert diff.std() == pytest.approx(4.0, rel=0.05)
    assert noisy.min() >= 0.0 and noisy.max() <= 120.0
    assert (noisy == 120.0).any() and (noisy == 0.0).any()


def test_resuming_at_frame_k_gives_the_same_frames() -> None:
    config = CollectionConfig(noise_kpa=5.0, interp_frames=4)
    whole = Schedule(config, seed=11).frames(0, 200)
    _ = Schedule(config, seed=11)  # a fresh schedule: nothing carried over
    resumed = Schedule(config, seed=11).frames(137, 200)
    assert np.array_equal(whole[137:], resumed)
    assert not np.array_equal(whole, Schedule(config, seed=12).frames(0, 200))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mode": "spiral"},
        {"max_pressure_kpa": 300.0},
        {"total_kpa": -1.0},
        {"total_kpa": 800.0},
        {"interp_frames": -1},
        {"period_s": 0.0},
    ],
)
def test_bad_configurations_are_refused(kwargs: dict) -> None:
    with pytest.raises(ConfigError):
        CollectionConfig(**kwargs)


def test_simulate_campaign_drives_the_arm_with_the_schedule() -> None:
    from softarm_ik.data.campaign import simulate_campaign
    from softarm_sim import SimulatorConfig

    config = SimulatorConfig.default()
    collection = CollectionConfig(total_kpa=200.0, interp_frames=2)
    run = simulate_campaign(config, 60, seed=4, collection=collection)
    assert run.commanded_kpa.shape == (60, 6) and run.tip_position_m.shape == (60, 3)
    assert np.array_equal(run.commanded_kpa, Schedule(collection, 4).frames(0, 60))
    assert np.allclose(np.diff(run.time_s), 3.0) and run.time_s[0] == 0.0
    assert run.arm_config["fingerprint"] == config.fingerprint(4)
    assert run.valid.mean() > 0.8
    # Same seed, same campaign; the tip moves with the command.
    again = simulate_campaign(config, 60, seed=4, collection=collection)
    assert np.array_equal(run.tip_position_m, again.tip_position_m, equal_nan=True)
    good = run.tip_position_m[run.valid]
    assert np.ptp(good[:, 0]) > 0.01
    # Resuming continues the schedule at the frame asked for.
    resumed = simulate_campaign(config, 10, seed=4, collection=collection, start_frame=50)
    assert np.array_equal(resumed.commanded_kpa, run.commanded_kpa[50:])
