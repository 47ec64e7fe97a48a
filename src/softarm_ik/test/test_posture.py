"""The posture monitor's math and states, without ROS."""

from __future__ import annotations

import math

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_common.geometry import quat_from_rotation_vector, quat_multiply
from softarm_ik.control.posture import (
    BaseReference,
    PostureMonitor,
    PostureState,
    angle_between_deg,
    mean_quaternion,
    tilt_deg,
)

SEC = 1_000_000_000
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
#: The simulated arm's base in world: x to world y, y to world z, z to world x.
SIM_BASE = np.array([0.5, 0.5, 0.5, 0.5])


def about(axis: str, degrees: float) -> np.ndarray:
    """The quaternion of a rotation about a coordinate axis."""
    vector = np.zeros(3)
    vector["xyz".index(axis)] = math.radians(degrees)
    return quat_from_rotation_vector(vector)


def test_tilt_of_hand_cases() -> None:
    assert tilt_deg(IDENTITY) == pytest.approx(0.0, abs=1e-9)
    assert tilt_deg(about("x", 30)) == pytest.approx(30.0)
    assert tilt_deg(about("y", -45)) == pytest.approx(45.0)
    assert tilt_deg(about("z", 70)) == pytest.approx(0.0, abs=1e-6)  # a yaw is no tilt
    assert tilt_deg(SIM_BASE) == pytest.approx(90.0)  # the sim's forearm is horizontal
    assert tilt_deg(-about("x", 30)) == pytest.approx(30.0)  # q and -q alike


def test_angle_from_a_reference() -> None:
    assert angle_between_deg(SIM_BASE, SIM_BASE) == pytest.approx(0.0, abs=1e-6)
    tilted = quat_multiply(SIM_BASE, about("x", 25))
    assert angle_between_deg(tilted, SIM_BASE) == pytest.approx(25.0)
    assert angle_between_deg(-tilted, SIM_BASE) == pytest.approx(25.0)
    # A yaw about the world's up axis changes the angle but not the tilt.
    yawed = quat_multiply(about("z", 40), SIM_BASE)
    assert angle_between_deg(yawed, SIM_BASE) == pytest.approx(40.0)
    assert tilt_deg(yawed) == pytest.approx(tilt_deg(SIM_BASE))


def test_mean_quaternion_treats_q_and_minus_q_alike() -> None:
    samples = np.array([quat_multiply(SIM_BASE, about("x", d)) for d in (-10, -5, 0, 5, 10)])
    samples[1::2] *= -1  # the same orientations, half with the other sign
    mean = mean_quaternion(samples)
    assert angle_between_deg(mean, SIM_BASE) == pytest.approx(0.0, abs=1e-6)
    assert mean[3] >= 0
    # A naive sum of these cancels out; the weighted mean leans to the heavy sample.
    heavy = mean_quaternion(samples[[0, 4]], np.array([3.0, 1.0]))
    assert angle_between_deg(heavy, samples[0]) < angle_between_deg(heavy, samples[4])


def test_reference_round_trips_through_the_model_meta() -> None:
    reference = BaseReference.from_samples(np.array([SIM_BASE, -SIM_BASE, SIM_BASE]))
    meta = reference.to_meta()
    assert meta["samples"] == 3 and meta["tilt_deg"] == pytest.approx(90.0)
    back = BaseReference.from_meta(meta)
    assert back is not None
    assert angle_between_deg(np.array(back.quaternion_xyzw), SIM_BASE) < 1e-6
    assert BaseReference.from_meta(None) is None
    with pytest.raises(ConfigError, match="retrain"):
        BaseReference.from_meta({"quaternion_xyzw": [0, 0, 0]})
    combined = BaseReference.combine([reference, BaseReference(tuple(IDENTITY), 1)])
    assert combined.samples == 4


def test_monitor_states_and_the_hold_until_below_warning() -> None:
    monitor = PostureMonitor(10.0, 20.0, stale_s=1.0, reference=BaseReference(tuple(SIM_BASE), 9))
    assert monitor.judge(0).state is PostureState.NONE
    readings = []
    for step, degrees in enumerate([2, 12, 14, 25, 15, 5, 12]):
        now = step * SEC // 2
        monitor.on_base(quat_multiply(SIM_BASE, about("x", degrees)), now)
        reading = monitor.judge(now)
        readings.append((reading.state, monitor.blocked, list(monitor.events)))
    states = [(s, b) for s, b, _ in readings]
    assert states == [
        (PostureState.OK, False),
        (PostureState.WARN, False),
        (PostureState.WARN, False),
        (PostureState.LIMIT, True),
        (PostureState.WARN, True),  # still held: not yet below the warning
        (PostureState.OK, False),
        (PostureState.WARN, False),
    ]
    events = [e for _, _, e in readings]
    assert events[0] == [] and events[2] == [] and events[4] == []  # said once per episode
    assert "12.0 deg from the reference" in events[1][0] and "warning 10.0" in events[1][0]
    assert "25.0 deg" in events[3][0] and "limit 20.0" in events[3][0]
    assert events[5][0].startswith("forearm posture back")
    assert "12.0 deg" in events[6][0]  # a new episode warns again
    reading = monitor.judge(5 * SEC)  # nothing for longer than stale_s
    assert reading.state is PostureState.STALE and "not watched" in monitor.events[0]
    assert reading.values()["posture_angle_deg"] == pytest.approx(12.0)


def test_monitor_without_a_reference_takes_the_first_pose() -> None:
    monitor = PostureMonitor(10.0, 20.0, stale_s=1.0)
    start = quat_multiply(about("x", 30), SIM_BASE)
    monitor.on_base(start, 0)
    assert monitor.reference_from_start
    monitor.on_base(np.full(4, math.nan), 1)  # an occluded sample is no pose
    assert monitor.judge(1).state is PostureState.OK
    monitor.on_base(quat_multiply(start, about("y", 21)), 2)
    reading = monitor.judge(2)
    assert reading.state is PostureState.LIMIT and reading.angle_deg == pytest.approx(21.0)
    with pytest.raises(ConfigError, match="below posture_limit_deg"):
        PostureMonitor(20.0, 10.0, stale_s=1.0)
