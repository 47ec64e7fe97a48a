"""Node plumbing shared by every softarm node: parameters, QoS, diagnostics, shutdown."""

from softarm_common.ros.diagnostics import Diagnostics
from softarm_common.ros.logs import log_severity, node_log
from softarm_common.ros.params import declare
from softarm_common.ros.qos import COMMAND_QOS, POSE_QOS, STATE_QOS, wait_delivered
from softarm_common.ros.run import run_node
from softarm_common.ros.time import from_stamp, to_stamp

__all__ = [
    "COMMAND_QOS",
    "POSE_QOS",
    "STATE_QOS",
    "Diagnostics",
    "declare",
    "from_stamp",
    "log_severity",
    "node_log",
    "run_node",
    "to_stamp",
    "wait_delivered",
]
