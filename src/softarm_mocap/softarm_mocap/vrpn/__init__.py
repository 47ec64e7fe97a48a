"""VRPN in pure Python (no rclpy): the wire codec, a tracker client and a tracker server."""

from softarm_mocap.vrpn.client import ConnectionState, VrpnClient
from softarm_mocap.vrpn.codec import DEFAULT_PORT, Decoder, TrackerReport, VrpnProtocolError
from softarm_mocap.vrpn.server import FrameReport, VrpnServer

__all__ = [
    "DEFAULT_PORT",
    "ConnectionState",
    "Decoder",
    "FrameReport",
    "TrackerReport",
    "VrpnClient",
    "VrpnProtocolError",
    "VrpnServer",
]
