"""Numbers read from CDR bytes agree with rclpy's own serialization, and short bytes fail."""

from __future__ import annotations

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import serialize_message

from softarm_common.cdr import CdrError, header_and_doubles, header_end


def pose_bytes(frame_id: str) -> bytes:
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_797_000_000, 123_456_789
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = 0.1, -0.25, 0.3125
    q.x, q.y, q.z, q.w = 0.5, -0.5, 0.5, -0.5
    return serialize_message(msg)


# Every frame_id length modulo 8: the pose's alignment after the string moves with it.
@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "base", "world", "x" * 7, "x" * 12])
def test_stamp_and_pose_of_a_pose_stamped(frame_id: str) -> None:
    data = pose_bytes(frame_id)
    stamp_ns, values = header_and_doubles(data, 7)
    assert stamp_ns == 1_797_000_000_123_456_789
    assert values == (0.1, -0.25, 0.3125, 0.5, -0.5, 0.5, -0.5)
    endian, end = header_end(data)
    assert endian == "<" and end == 12 + len(frame_id) + 1  # the string's length counts its NUL


def test_bytes_too_short_are_a_cdr_error() -> None:
    data = pose_bytes("softarm_base")
    with pytest.raises(CdrError, match="too short"):
        header_and_doubles(data[:-8], 7)
    with pytest.raises(CdrError, match="too short"):
        header_end(data[:10])
    with pytest.raises(CdrError):
        header_and_doubles(b"", 3)
