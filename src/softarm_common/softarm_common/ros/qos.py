"""The QoS of each topic, as the architecture fixes it."""

from rclpy.qos import (
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

#: ``pressure_command``: every command counts, so reliable, depth 10.
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE
)

#: ``valve_state``, ``controller_state``, ``target``: reliable state streams.
STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE
)

#: ``tip_pose``: sensor data (best effort, shallow) by default.
POSE_QOS = qos_profile_sensor_data
