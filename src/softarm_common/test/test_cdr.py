"""CDR bytes read and written agree with rclpy's own serialization, and short bytes fail."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock

from softarm_common.cdr import (
    CdrError,
    PoseWriter,
    ValveStateWriter,
    clock_bytes,
    header_and_doubles,
    header_end,
    headers_and_doubles,
    valve_state,
)
from softarm_msgs.msg import ValveState

FRAMES = ["", "a", "ab", "abc", "base", "world", "x" * 7, "x" * 12, "softarm_base"]
STAMP_NS = 1_797_000_000_123_456_789


def pose_bytes(frame_id: str) -> bytes:
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(STAMP_NS, 1_000_000_000)
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = 0.1, -0.25, 0.3125
    q.x, q.y, q.z, q.w = 0.5, -0.5, 0.5, -0.5
    return serialize_message(msg)


# Every frame_id length modulo 8: the pose's alignment after the string moves with it.
@pytest.mark.parametrize("frame_id", FRAMES)
def test_stamp_and_pose_of_a_pose_stamped(frame_id: str) -> None:
    data = pose_bytes(frame_id)
    stamp_ns, values = header_and_doubles(data, 7)
    assert stamp_ns == STAMP_NS
    assert values == (0.1, -0.25, 0.3125, 0.5, -0.5, 0.5, -0.5)
    endian, end = header_end(data)
    assert endian == "<" and end == 12 + len(frame_id) + 1  # the string's length counts its NUL


def stamped_pose(frame_id: str, k: int) -> bytes:
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_797_000_000 + k, 999_999_000 - k
    msg.pose.position.x, msg.pose.position.y = 0.001 * k, math.nan if k == 2 else -0.5
    msg.pose.orientation.w = 1.0 - 0.01 * k
    return serialize_message(msg)


@pytest.mark.parametrize("frame_id", FRAMES)
def test_many_poses_read_at_once_are_each_read_alone(frame_id: str) -> None:
    batch = [stamped_pose(frame_id, k) for k in range(5)]
    stamps, values = headers_and_doubles(batch, 7)
    for k, data in enumerate(batch):
        stamp, alone = header_and_doubles(data, 7)
        assert stamps[k] == stamp == (1_797_000_000 + k) * 1_000_000_000 + 999_999_000 - k
        assert np.array_equal(values[k], alone, equal_nan=True)
    assert np.isnan(values[2, 1]) and values[4, 6] == 0.96


def big_endian_pose(frame_id: str, k: int) -> bytes:
    """A ``PoseStamped`` as a big-endian CDR writer sends it (rclpy writes little-endian)."""
    name = frame_id.encode() + b"\0"
    body = struct.pack(">iII", 1_797_000_000 + k, 999_999_000 - k, len(name)) + name
    body += b"\0" * (-len(body) % 8)
    return b"\x00\x00\x00\x00" + body + struct.pack(">7d", 0.001 * k, -0.5, 0, 0, 0, 0, 1)


def test_a_batch_of_mixed_layouts_is_read_message_by_message() -> None:
    batch = [stamped_pose("a", 0), stamped_pose("softarm_base", 1), stamped_pose("abc", 2)]
    batch.append(big_endian_pose("abc", 3))
    assert len(batch[3]) == len(batch[2])  # same size, other byte order
    stamps, values = headers_and_doubles(batch, 7)
    for k, data in enumerate(batch):
        stamp, alone = header_and_doubles(data, 7)
        assert stamps[k] == stamp and np.array_equal(values[k], alone, equal_nan=True)
    assert values[3, 0] == 0.003 and stamps[3] == 1_797_000_003_999_998_997
    with pytest.raises(CdrError):
        headers_and_doubles([stamped_pose("ab", 0), stamped_pose("ab", 1)[:40]], 7)
    assert headers_and_doubles([], 7)[1].shape == (0, 7)


def test_bytes_too_short_are_a_cdr_error() -> None:
    data = pose_bytes("softarm_base")
    with pytest.raises(CdrError, match="too short"):
        header_and_doubles(data[:-8], 7)
    with pytest.raises(CdrError, match="too short"):
        header_end(data[:10])
    with pytest.raises(CdrError):
        header_and_doubles(b"", 3)


@pytest.mark.parametrize("frame_id", FRAMES)
def test_written_poses_are_rclpys_bytes(frame_id: str) -> None:
    writer = PoseWriter(frame_id)
    written = writer.of((0.1, -0.25, 0.3125), (0.5, -0.5, 0.5, -0.5), STAMP_NS)
    # rmw leaves alignment padding unset, so the bytes are compared as messages.
    reference = pose_bytes(frame_id)
    assert len(written) == len(reference)
    assert deserialize_message(written, PoseStamped) == deserialize_message(reference, PoseStamped)
    # The writer keeps no state between messages: a second pose is its own.
    again = deserialize_message(writer.of((1.0, 2.0, 3.0), (0, 0, 0, 1.0), 5), PoseStamped)
    assert (again.header.stamp.sec, again.header.stamp.nanosec) == (0, 5)
    assert again.pose.position.z == 3.0 and again.header.frame_id == frame_id


@pytest.mark.parametrize("frame_id", FRAMES)
@pytest.mark.parametrize("detail", ["", "ok", "vented: watchdog (no command for 7.0 s)", "ü°"])
def test_written_valve_states_are_rclpys_bytes(frame_id: str, detail: str) -> None:
    commanded = [0.0, 12.5, 250.0, 3.0, 0.25, 100.0]
    measured = [math.nan, 1.0, -0.5, 249.75, 0.0, 7.0]
    msg = ValveState()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(STAMP_NS, 1_000_000_000)
    msg.commanded_kpa, msg.measured_kpa = commanded, measured
    msg.enabled, msg.status, msg.detail = True, ValveState.DEVICE_ERROR, detail
    written = ValveStateWriter(frame_id).of(
        STAMP_NS, commanded, measured, enabled=True, status=3, detail=detail
    )
    assert len(written) == len(serialize_message(msg))
    back = deserialize_message(written, ValveState)
    assert back.header == msg.header and back.detail == detail
    assert back.status == 3 and back.enabled
    assert list(back.commanded_kpa) == commanded
    assert math.isnan(back.measured_kpa[0]) and list(back.measured_kpa[1:]) == measured[1:]
    assert repr(header_and_doubles(written, 12)) == repr((STAMP_NS, (*commanded, *measured)))


def test_written_clock_is_rclpys_bytes() -> None:
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(STAMP_NS, 1_000_000_000)
    assert clock_bytes(STAMP_NS) == serialize_message(msg)


@pytest.mark.parametrize("frame_id", ["", "abc", "softarm_base"])
def test_valve_states_read_from_rclpys_bytes(frame_id: str) -> None:
    msg = ValveState()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 34
    msg.commanded_kpa = [float(i) for i in range(6)]
    msg.measured_kpa = [math.nan] * 6
    msg.enabled, msg.status, msg.detail = False, ValveState.VENTED_WATCHDOG, "vented: wätchdog"
    data = serialize_message(msg)
    state = valve_state(data)
    assert state.stamp_ns == 12_000_000_034 and state.commanded_kpa == (0, 1, 2, 3, 4, 5)
    assert all(math.isnan(v) for v in state.measured_kpa)
    assert (state.enabled, state.status, state.detail) == (False, 1, "vented: wätchdog")
    for cut in (len(data) - 3, len(data) - 30, 20):
        with pytest.raises(CdrError, match="too short"):
            valve_state(data[:cut])
