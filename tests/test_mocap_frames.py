"""Mocap math without ROS: frames, validity, rigid fits, stamps, body tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from rotations import axis_angle, quaternions, same_rotation, vectors

from softarm_common.errors import ConfigError
from softarm_common.geometry import quat_rotate
from softarm_mocap.bodies import BodyTracker
from softarm_mocap.frames import (
    Y_UP_TO_Z_UP,
    Pose,
    WorldFrame,
    fit_rigid,
    invalid_reason,
    tip_in_base,
)
from softarm_mocap.stamping import ServerClockOffset


@settings(max_examples=40, deadline=None)
@given(vectors, quaternions, vectors, quaternions)
def test_pose_inverse_and_tip_in_base(pb: list, qb: list, pt: list, qt: list) -> None:
    base, tip = Pose.of(pb, qb), Pose.of(pt, qt)
    identity = base.compose(base.inverse())
    np.testing.assert_allclose(identity.position, 0, atol=1e-9)
    assert same_rotation(identity.orientation, np.array([0, 0, 0, 1.0]))
    relative = tip_in_base(base, tip)
    back = base.compose(relative)
    np.testing.assert_allclose(back.position, tip.position, atol=1e-9)
    assert same_rotation(back.orientation, tip.orientation)


@settings(max_examples=60, deadline=None)
@given(vectors, quaternions, vectors, quaternions)
def test_the_float_paths_equal_the_pose_algebra(pb: list, qb: list, pt: list, qt: list) -> None:
    # world_pose and tip_in_base compute on Python floats; Pose's numpy algebra is the
    # reference they must agree with.
    base, tip = Pose.of(pb, qb), Pose.of(pt, qt)
    reference = base.inverse().compose(tip)
    got = tip_in_base(base, tip)
    np.testing.assert_allclose(got.position, reference.position, atol=1e-12)
    np.testing.assert_allclose(got.orientation, reference.orientation, atol=1e-12)
    for scale, up_axis in ((0.001, "y"), (1.0, "z")):
        raw = [c * 1000 for c in pt]
        reference = Pose.of(np.asarray(raw) * scale, qt)
        if up_axis == "y":
            reference = Y_UP_TO_Z_UP.compose(reference)
        got = WorldFrame(scale, up_axis).world_pose(raw, qt)
        np.testing.assert_allclose(got.position, reference.position, atol=1e-12)
        np.testing.assert_allclose(got.orientation, reference.orientation, atol=1e-12)


def test_tip_in_base_for_a_known_geometry() -> None:
    # Base at (1, 2, 0) turned 90 degrees about z; tip 0.3 m along world +y from it.
    base = Pose.of([1, 2, 0], axis_angle((0, 0, 1), 90))
    tip = Pose.of([1, 2.3, 0], axis_angle((0, 0, 1), 90))
    relative = tip_in_base(base, tip)
    np.testing.assert_allclose(relative.position, [0.3, 0, 0], atol=1e-12)
    np.testing.assert_allclose(relative.orientation, [0, 0, 0, 1], atol=1e-12)


def test_y_up_becomes_z_up() -> None:
    frame = WorldFrame(position_scale=0.001, up_axis="y")
    up = frame.world_pose([0, 1000, 0], [0, 0, 0, 1])
    np.testing.assert_allclose(up.position, [0, 0, 1], atol=1e-12)  # Y-up's up is Z-up's up
    toward_viewer = frame.world_pose([0, 0, 1000], [0, 0, 0, 1])
    np.testing.assert_allclose(toward_viewer.position, [0, -1, 0], atol=1e-12)
    # A body turned about the vertical axis in Y-up is turned about Z in Z-up.
    turned = frame.world_pose([0, 0, 0], axis_angle((0, 1, 0), 30))
    body_x = quat_rotate(turned.orientation, [1, 0, 0])
    expected = quat_rotate(frame.world_pose([0, 0, 0], [0, 0, 0, 1]).orientation, [1, 0, 0])
    # The body's x axis stays horizontal (z = 0) and turned by 30 degrees about z.
    assert abs(body_x[2]) < 1e-12
    angle = math.degrees(math.atan2(body_x[1], body_x[0]) - math.atan2(expected[1], expected[0]))
    assert angle == pytest.approx(30)  # +30 about the up axis stays +30 about the up axis
    z_up = WorldFrame(position_scale=2.0, up_axis="z").world_pose([1, 2, 3], [0, 0, 0, 2])
    np.testing.assert_allclose(z_up.position, [2, 4, 6])
    np.testing.assert_allclose(z_up.orientation, [0, 0, 0, 1])
    with pytest.raises(ConfigError, match="up_axis"):
        WorldFrame(up_axis="x")
    with pytest.raises(ConfigError, match="position_scale"):
        WorldFrame(position_scale=0.0)


@pytest.mark.parametrize(
    ("position", "quat", "reason"),
    [
        ((0.1, 0.2, 0.3), (0, 0, 0, 1), None),
        ((0.1, 0.2, 0.3), (0, 0, 0.6, 0.8005), None),
        ((999999.9999,) * 3, (999999.9999,) * 4, "sentinel"),
        ((1.0, 99999.0, 2.0), (0, 0, 0, 1), "sentinel"),
        ((1.0, 2.0, -99999.0), (0, 0, 0, 1), "sentinel"),
        ((math.nan, 0, 0), (0, 0, 0, 1), "nan"),
        ((0, 0, 0), (0, 0, math.inf, 1), "nan"),
        ((0, 0, 0), (0, 0, 0, 0), "zero_quaternion"),
        ((0, 0, 0), (0, 0, 0, 0.5), "non_unit_quaternion"),
        # Magnitudes that sum past the sentinel, none of them at it: usable (mm units).
        ((60000.0, -60000.0, 1.0), (0, 0, 0, 1), None),
        ((60000.0, -60000.0, 1.0), (0, 0, 0, 0.5), "non_unit_quaternion"),
        ((60000.0, math.nan, 1.0), (0, 0, 0, 1), "nan"),
    ],
)
def test_invalid_poses_are_told_apart(position: tuple, quat: tuple, reason: str | None) -> None:
    assert invalid_reason(position, quat) == reason


def test_fit_rigid_recovers_a_pose_and_rejects_collinear_markers() -> None:
    rng = np.random.default_rng(3)
    layout = rng.normal(size=(4, 3)) * 0.05
    truth = Pose.of([0.4, -0.2, 1.1], axis_angle((1, 2, 3), 140))
    fitted, rms = fit_rigid(layout, truth.transform(layout))
    np.testing.assert_allclose(fitted.position, truth.position, atol=1e-12)
    assert same_rotation(fitted.orientation, truth.orientation)
    assert rms < 1e-12
    with pytest.raises(ValueError, match="collinear"):
        fit_rigid(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]]), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="at least 3"):
        fit_rigid(layout[:2], layout[:2])


def test_server_clock_offset_is_the_least_delay_and_follows_steps() -> None:
    offset = ServerClockOffset(window_s=1.0, jump_s=0.5)
    base = 10**18
    delays_ms = [5, 3, 9, 4, 3, 12]
    stamps = []
    for i, delay in enumerate(delays_ms):
        server = 1_000_000_000 + i * 10_000_000
        arrival = base + server + delay * 1_000_000
        stamps.append(offset.stamp(server, arrival))
        assert stamps[-1] <= arrival
    # After the 3 ms report, stamps are server time plus 3 ms: spacing preserved.
    assert np.diff(stamps[1:]).tolist() == [10_000_000] * 4
    assert offset.offset_ns == base + 3_000_000
    # The server clock steps back by 5 s: the estimate starts over.
    assert offset.restarts == 0
    server = 1_000_000_000 - 5_000_000_000
    assert offset.stamp(server, base + 2_000_000_000) == base + 2_000_000_000
    assert offset.restarts == 1 and "went back 5.050 s" in offset.last_restart
    offset.reset()  # a new connection: not a restart of its own
    assert offset.offset_ns is None and offset.restarts == 1


def test_server_stamps_keep_their_spacing_through_a_stall() -> None:
    """A stalled node reads a backlog at once: server stamps keep the capture spacing."""
    ms = 1_000_000
    offset = ServerClockOffset(window_s=10.0, jump_s=1.0, persist_s=2.0)
    base = 5 * 10**12
    stamps = []
    for i in range(3000):  # 30 s at 100 Hz; the node stalls 15 s from 10 s on
        server = i * 10 * ms
        arrival = base + server + 2 * ms
        if 1000 <= i < 2500:
            arrival = base + 25_000 * ms + (i - 1000) * 10_000  # the backlog, 10 us apart
        stamps.append(offset.stamp(server, arrival))
        assert stamps[-1] <= arrival
    # Every report keeps its server spacing, the backlog included: no burst of one time.
    assert np.diff(stamps).tolist() == [10 * ms] * 2999
    assert offset.offset_ns == base + 2 * ms
    assert offset.restarts == 0  # a drained backlog moves nothing
    # Our clock steps forward by 5 s for good: after persist_s the estimate follows.
    for i in range(3000, 3400):
        last = offset.stamp(i * 10 * ms, base + 5_000 * ms + i * 10 * ms + 2 * ms)
    assert last == base + 5_000 * ms + 3399 * 10 * ms + 2 * ms
    assert offset.restarts == 1 and "stayed 5.000 s later" in offset.last_restart
    # Then back by 3 s: the stamps follow at once, and the restart says so.
    arrival = base + 2_000 * ms + 3400 * 10 * ms + 2 * ms
    assert offset.stamp(3400 * 10 * ms, arrival) == arrival
    assert offset.restarts == 2
    assert "3.000 s earlier than the least delay allows" in offset.last_restart


def test_body_tracker_drops_counts_and_goes_stale() -> None:
    tracker = BodyTracker(WorldFrame(0.001), "Tip@xingying", "Base", stale_timeout_s=0.5)
    ident = (0, 0, 0, 1)
    # A tip before any base: no tip pose, counted.
    update = tracker.update("Tip", 0, (0, 0, 300), ident, now_s=0.0)
    assert update.world is not None and update.tip is None and tracker.tip_without_base == 1
    tracker.update("Base", 0, (100, 0, 0), ident, now_s=0.1)
    update = tracker.update("Tip", 0, (100, 0, 300), ident, now_s=0.2)
    np.testing.assert_allclose(update.tip.position, [0, 0, 0.3])
    # Lost tracking: dropped with its reason.
    assert tracker.update("Tip", 0, (999999.9999,) * 3, (999999.9999,) * 4, 0.3).world is None
    assert tracker.bodies["Tip"].dropped == {"sentinel": 1}
    assert tracker.update("Tip", 3, (1, 2, 3), ident, 0.3) is None and tracker.other_sensors == 1
    # Silence past the timeout: stale once, then recovered by the next valid pose.
    assert [s.name for s in tracker.newly_stale(0.65, since_s=0.0)] == ["Base"]
    assert [s.name for s in tracker.newly_stale(0.75, since_s=0.0)] == ["Tip"]
    assert tracker.newly_stale(5.0, since_s=0.0) == []
    assert tracker.bodies["Tip"].stale_events == 1
    # A stale base gives no tip pose even when the tip is back.
    update = tracker.update("Tip", 0, (0, 0, 0), ident, 5.1)
    assert update.recovered and update.tip is None
    assert tracker.implausible_position is None
    tracker.update("Base", 0, (60000, 0, 0), ident, 5.2)
    assert tracker.implausible_position is not None  # 60 m away: wrong units?
    with pytest.raises(ConfigError, match="both"):
        BodyTracker(WorldFrame(), "Tip", "Tip@host")


def test_body_tracker_with_a_fixed_base_transform() -> None:
    base = Pose.of([0, 0, 1.0], axis_angle((1, 0, 0), 180))  # hanging arm: base z points down
    tracker = BodyTracker(WorldFrame(), "Tip", "", base_transform=base)
    update = tracker.update("Tip", 0, (0, 0, 0.7), (1, 0, 0, 0), now_s=0.0)
    np.testing.assert_allclose(update.tip.position, [0, 0, 0.3], atol=1e-12)
    assert same_rotation(update.tip.orientation, np.array([0, 0, 0, 1.0]))
    rate = tracker.bodies["Tip"]
    assert rate.rate_hz(0.0) is None
    tracker.update("Tip", 0, (0, 0, 0.7), (1, 0, 0, 0), now_s=0.5)
    assert rate.rate_hz(1.0) == pytest.approx(1.0)


def test_body_tracker_drops_a_tip_out_of_reach_and_counts_it() -> None:
    tracker = BodyTracker(WorldFrame(1.0), "Tip", "", max_reach_m=0.8)
    ident = (0, 0, 0, 1)
    assert tracker.update("Tip", 0, (0, 0, 0.3), ident, now_s=0.0).tip is not None
    far = tracker.update("Tip", 0, (5e4, 0, 0), ident, now_s=0.1)
    assert far.world is not None and far.tip is None
    assert tracker.tip_out_of_reach == 1
    np.testing.assert_allclose(tracker.farthest_tip, [5e4, 0, 0])
    with pytest.raises(ConfigError, match="max_reach_m"):
        BodyTracker(WorldFrame(1.0), "Tip", "", max_reach_m=0.0)


def test_name_lists_in_log_lines_are_bounded() -> None:
    from softarm_mocap.bodies import name_list

    assert name_list([]) == "none"
    assert name_list(["a", "b"]) == "a, b"
    names = [f"body_{i}" for i in range(3000)]
    assert name_list(names) == "body_0, body_1, body_2, body_3, body_4 and 2995 more"
