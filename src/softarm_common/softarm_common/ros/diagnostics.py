"""Publishing a node's health on ``/diagnostics``."""

from __future__ import annotations

from collections.abc import Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


class Diagnostics:
    """One node's ``/diagnostics`` publisher: a named status with key-value details."""

    def __init__(self, node: Node, hardware_id: str = "") -> None:
        self._node = node
        self._hardware_id = hardware_id
        self._publisher = node.create_publisher(DiagnosticArray, "/diagnostics", 10)

    def publish(
        self, level: bytes | int, message: str, values: Mapping[str, object], name: str = ""
    ) -> DiagnosticArray:
        """Publish one status; ``name`` defaults to the node's name.

        ``level`` is one of OK, WARN, ERROR, STALE (bytes, as rclpy defines them) or
        the same as an int.
        """
        status = DiagnosticStatus(
            level=level if isinstance(level, bytes) else bytes([level]),
            name=name or self._node.get_fully_qualified_name(),
            message=message,
            hardware_id=self._hardware_id,
            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        self._publisher.publish(array)
        return array
