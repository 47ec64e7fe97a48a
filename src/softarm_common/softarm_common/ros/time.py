"""Conversions between ROS stamps and integer nanoseconds."""

from builtin_interfaces.msg import Time


def to_stamp(nanoseconds: int) -> Time:
    """Return the ``builtin_interfaces/Time`` of ``nanoseconds`` since the epoch."""
    seconds, rest = divmod(int(nanoseconds), 1_000_000_000)
    return Time(sec=seconds, nanosec=rest)


def from_stamp(stamp: Time) -> int:
    """Return a stamp as integer nanoseconds since the epoch."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec
