"""``PoseStamped`` messages filled in place, for nodes that publish hundreds a second."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseStamped


class PoseMessage:
    """One ``PoseStamped`` in ``frame_id``, filled in place for each publish.

    ``Publisher.publish`` copies the message out before it returns, so a node that
    publishes from one thread can reuse one message instead of building six objects
    (the message, its header, stamp, pose, point and quaternion) for each pose.
    """

    def __init__(self, frame_id: str) -> None:
        self.msg = PoseStamped()
        self.msg.header.frame_id = frame_id
        self._stamp = self.msg.header.stamp
        self._position = self.msg.pose.position
        self._orientation = self.msg.pose.orientation

    def of(self, position: np.ndarray, orientation_xyzw: np.ndarray, stamp_ns: int) -> PoseStamped:
        """The message, now holding this pose stamped ``stamp_ns`` (ns since the epoch)."""
        self._stamp.sec, self._stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        point, quaternion = self._position, self._orientation
        point.x, point.y, point.z = position.tolist()
        quaternion.x, quaternion.y, quaternion.z, quaternion.w = orientation_xyzw.tolist()
        return self.msg
