"""The simulated arm: physics end to end, sensors, seeds and batches."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_common.errors import CommandRejectedError
from softarm_common.geometry import compose, quat_conjugate, quat_rotate
from softarm_sim import SimulatedArm, SimulationError, SimulatorConfig

CONFIG = SimulatorConfig.default()
IDEAL = CONFIG.replace(gain_variation=0.0, sag_compliance_per_m2=0.0)


def settle(arm: SimulatedArm, command: list[float], seconds: float = 60.0) -> np.ndarray:
    arm.step(np.array(command, dtype=float), seconds)
    return arm.tip_position_m[0]


def test_an_unpressurised_arm_without_gravity_is_straight() -> None:
    arm = SimulatedArm(IDEAL)
    np.testing.assert_allclose(
        arm.tip_position_m[0], [0, 0, sum(IDEAL.arm.segment_lengths_m)], atol=1e-12
    )
    np.testing.assert_allclose(settle(arm, [0] * 6), [0, 0, 0.3], atol=1e-12)


def test_segments_of_different_lengths_and_a_tool_shape_the_tip() -> None:
    arm = SimulatedArm(IDEAL.replace(segment_lengths_m=(0.14, 0.10), tool_length_m=0.03))
    np.testing.assert_allclose(settle(arm, [0] * 6), [0, 0, 0.27], atol=1e-12)
    # Bent, the shorter arm reaches less far than the packaged one.
    short = settle(arm, [250, 0, 0, 250, 0, 0])
    long = settle(SimulatedArm(IDEAL), [250, 0, 0, 250, 0, 0])
    assert long[0] < short[0] < -0.05


def test_the_seed_is_part_of_a_simulated_arms_identity() -> None:
    zero, one = SimulatedArm(CONFIG, seed=0), SimulatedArm(CONFIG, seed=1)
    assert zero.fingerprint != one.fingerprint
    assert zero.record()["seed"] == 0 and one.record()["description"] == CONFIG.arm.to_dict()
    assert zero.fingerprint == SimulatedArm(CONFIG, seed=0, batch=3).fingerprint


def test_common_mode_pressure_does_not_bend_the_arm() -> None:
    arm = SimulatedArm(IDEAL)
    np.testing.assert_allclose(settle(arm, [200.0] * 3 + [90.0] * 3), [0, 0, 0.3], atol=1e-12)


def test_pressurising_one_side_bends_away_from_it_by_a_tenth_of_a_metre_or_more() -> None:
    arm = SimulatedArm(CONFIG)
    tip = settle(arm, [250, 0, 0, 250, 0, 0])  # actuators a sit at +x
    assert tip[0] < -0.1
    # About 0.2 m of travel across the pressure range (a to the b/c side and back).
    opposite = settle(arm, [0, 250, 250, 0, 250, 250])
    assert 0.15 < opposite[0] - tip[0] < 0.4


def test_gravity_sags_the_tip_less_when_the_actuators_are_stiff() -> None:
    arm = SimulatedArm(CONFIG.replace(gain_variation=0.0))
    limp = settle(arm, [0] * 6)
    assert -0.03 < limp[1] < -0.005  # gravity is -y: a sag of millimetres, not centimetres
    assert abs(limp[0]) < 1e-12
    stiff = settle(arm, [200] * 6)
    assert limp[1] < stiff[1] < 0
    sideways = SimulatedArm(CONFIG.replace(gain_variation=0.0, gravity_direction=(1, 0, 0)))
    assert settle(sideways, [0] * 6)[0] == pytest.approx(-limp[1], rel=1e-9)


def test_commands_are_validated_and_clipped() -> None:
    arm = SimulatedArm(CONFIG)
    with pytest.raises(CommandRejectedError, match="NaN"):
        arm.step(np.array([0, 0, np.nan, 0, 0, 0]), 1.0)
    with pytest.raises(CommandRejectedError, match="shape"):
        arm.step(np.zeros(5), 1.0)
    with pytest.raises(SimulationError, match="dt_s"):
        arm.step(np.zeros(6), 0.0)
    assert arm.time_s == 0.0
    arm.step(np.array([400, -5, 10, 250, 0, 1]), 30.0)
    np.testing.assert_allclose(arm.commanded_kpa[0], [250, 0, 10, 250, 0, 1])
    assert arm.applied_kpa.max() <= CONFIG.max_pressure_kpa
    assert arm.time_s == 30.0


def test_sensors_have_the_configured_noise_and_dropouts() -> None:
    config = CONFIG.replace(mocap_dropout_probability=0.3)
    arm = SimulatedArm(config, seed=5, batch=2000)
    arm.step(np.array([100, 50, 0, 0, 50, 100.0]), 30.0)
    noise = arm.measured_kpa - arm.applied_kpa
    assert noise.std() == pytest.approx(config.pressure_noise_kpa, rel=0.05)
    sample = arm.mocap_sample()
    assert 0.25 < 1 - sample.valid.mean() < 0.35
    assert np.isnan(sample.position_m[~sample.valid]).all()
    assert np.isnan(sample.orientation_xyzw[~sample.valid]).all()
    error = sample.position_m[sample.valid] - arm.tip_position_m[sample.valid]
    assert error.std() == pytest.approx(config.mocap_noise_m, rel=0.1)
    np.testing.assert_allclose(np.linalg.norm(sample.orientation_xyzw[sample.valid], axis=1), 1)


def run(arm: SimulatedArm, commands: np.ndarray) -> list[np.ndarray]:
    rows = []
    for command in commands:
        arm.step(command, 3.0)
        sample = arm.mocap_sample()
        rows.append(np.concatenate([arm.measured_kpa.ravel(), sample.position_m.ravel()]))
    return rows


def test_the_same_seed_gives_the_same_data_and_reset_repeats_it() -> None:
    commands = np.random.default_rng(1).uniform(0, 250, (30, 6))
    first, again = SimulatedArm(CONFIG, seed=7), SimulatedArm(CONFIG, seed=7)
    a, b = run(first, commands), run(again, commands)
    np.testing.assert_array_equal(np.array(a), np.array(b))
    first.reset()
    np.testing.assert_array_equal(np.array(run(first, commands)), np.array(a))
    other = SimulatedArm(CONFIG, seed=8)
    assert not np.allclose(other.gains, first.gains)
    assert not np.allclose(np.array(run(other, commands)), np.array(a), equal_nan=True)


def test_a_batch_equals_independent_runs_of_the_same_arm() -> None:
    rng = np.random.default_rng(2)
    commands = rng.uniform(0, 250, (25, 3, 6))
    batch = SimulatedArm(CONFIG, seed=4, batch=3)
    singles = [SimulatedArm(CONFIG, seed=4) for _ in range(3)]
    for step in commands:
        batch.step(step, 3.0)
        for i, single in enumerate(singles):
            single.step(step[i], 3.0)
    for i, single in enumerate(singles):
        np.testing.assert_allclose(batch.tip_position_m[i], single.tip_position_m[0], atol=1e-15)
        np.testing.assert_allclose(batch.elongation_m[i], single.elongation_m[0], atol=1e-15)


def test_world_poses_compose_to_the_tip_in_the_base_frame() -> None:
    arm = SimulatedArm(CONFIG, batch=2)
    arm.step(np.array([[50, 150, 0, 0, 200, 20], [0, 0, 0, 250, 0, 0.0]]), 10.0)
    base_p, base_q = arm.base_pose_world()
    tip_p, tip_q = arm.tip_pose_world()
    local_p = quat_rotate(quat_conjugate(base_q), tip_p - base_p)
    np.testing.assert_allclose(local_p, arm.tip_position_m, atol=1e-12)
    _, back_q = compose(np.zeros(3), quat_conjugate(base_q), np.zeros(3), tip_q)
    np.testing.assert_allclose(np.abs(np.sum(back_q * arm.tip_orientation_xyzw, axis=1)), 1.0)
    # Default mount: world z is up, which is the base's +y.
    np.testing.assert_allclose(
        quat_rotate(base_q[0], np.array([0, 1.0, 0])), [0, 0, 1], atol=1e-12
    )
