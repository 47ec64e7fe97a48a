"""A node's logger as the ROS-free logic names its severities.

rclpy refuses one call site logging at two severities (``ValueError: Logger severity
cannot be changed between calls``), so a message whose severity is data goes through
one call per severity here.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from rclpy.node import Node


def node_log(node: Node) -> Callable[[int, str], None]:
    """Return a callback that logs ``message`` on ``node`` at a ``logging`` level."""

    def log(level: int, text: str) -> None:
        if level >= logging.ERROR:
            severity = "error"
        else:
            severity = "warning" if level >= logging.WARNING else "info"
        log_severity(node, severity, text)

    return log


def log_severity(node: Node, severity: str, text: str) -> None:
    """Log ``text`` on ``node`` at ``severity``: ``"error"``, ``"warning"`` or else info."""
    logger = node.get_logger()
    if severity == "error":
        logger.error(text)
    elif severity == "warning":
        logger.warning(text)
    else:
        logger.info(text)
