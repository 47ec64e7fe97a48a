"""The thin ROS side the subcommands share: ``CommandNode`` (rclpy up, one node, clean stop).

SIGINT and SIGTERM only set ``CommandNode.stop``: the command's loop sees it, ends,
and ``CommandNode`` then destroys the node and shuts rclpy down, so Ctrl-C never
leaves a traceback or a half-written line.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Sequence
from types import FrameType, TracebackType

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


class CommandNode:
    """rclpy initialised with one node; ``stop`` is set by SIGINT/SIGTERM."""

    def __init__(self, name: str, ros_args: Sequence[str] = ()) -> None:
        self._name = f"{name}_{os.getpid()}"
        self._ros_args = ["softarm", *ros_args]
        self.stop = threading.Event()
        self._previous: dict[int, object] = {}

    def __enter__(self) -> CommandNode:
        rclpy.init(args=self._ros_args, signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(self._name)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._on_signal)
        return self

    def _on_signal(self, _signum: int, _frame: FrameType | None) -> None:
        self.stop.set()

    def spin(self, seconds: float) -> None:
        """Run callbacks for ``seconds`` or until stopped."""
        deadline = time.monotonic() + seconds
        while not self.stop.is_set():
            left = deadline - time.monotonic()
            if left <= 0:
                return
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def __exit__(
        self,
        _type: type[BaseException] | None,
        _value: BaseException | None,
        _tb: TracebackType | None,
    ) -> None:
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown()
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
