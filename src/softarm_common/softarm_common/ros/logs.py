"""A node's logger as the ``(level, message)`` callback the ROS-free logic takes."""

from __future__ import annotations

import logging
from collections.abc import Callable

from rclpy.node import Node


def node_log(node: Node) -> Callable[[int, str], None]:
    """Return a callback that logs ``message`` on ``node`` at a ``logging`` level."""

    def log(level: int, text: str) -> None:
        logger = node.get_logger()
        if level >= logging.ERROR:
            logger.error(text)
        elif level >= logging.WARNING:
            logger.warning(text)
        else:
            logger.info(text)

    return log
