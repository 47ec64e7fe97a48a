"""Severities that are data log through one call site per severity (rclpy's rule)."""

from __future__ import annotations

import rclpy
from rclpy.context import Context

from softarm_common.ros.logs import log_severity


def test_one_helper_logs_at_every_severity_in_turn() -> None:
    context = Context()
    rclpy.init(args=["test"], context=context)
    node = rclpy.create_node("logs", context=context)
    try:
        # A single `getattr(logger, severity)(text)` call site raises on the second.
        for severity in ("warning", "info", "error", "info", "warning"):
            log_severity(node, severity, f"a {severity} line")
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
