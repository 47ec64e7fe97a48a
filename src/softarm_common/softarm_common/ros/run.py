"""Running a node until it finishes or is signalled, then closing it while ROS still works.

rclpy's own signal handling shuts the context down before our code runs, so a
node could no longer publish its last state. Here SIGINT and SIGTERM only set
a flag; the loop ends, the node's ``close()`` runs (the valve bridge vents
there), and only then is the node destroyed and rclpy shut down.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
from rclpy.executors import Executor, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from softarm_common.cli import report_error
from softarm_common.errors import SoftarmError
from softarm_common.ros.params import refuse_undeclared

#: How long the loop may block before it looks at the stop flag again.
_SPIN_PERIOD_S = 0.05


def run_node(
    make_node: Callable[[], Node],
    args: Sequence[str] | None = None,
    *,
    threads: int = 1,
) -> int:
    """Create the node, spin it, close it; return the process exit code.

    The node may define ``close()`` (called once on the way out, ROS still up),
    ``finished`` (a bool property: true ends the loop) and ``exit_code``.
    A ``SoftarmError`` while building the node is reported as one line
    (``<executable>: error: <message>``) and exit code 2, not a traceback: it is
    the user's configuration to fix (``softarm_common.cli``'s rule).
    """
    rclpy.init(
        args=list(args) if args is not None else sys.argv,
        signal_handler_options=SignalHandlerOptions.NO,
    )
    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    node: Node | None = None
    executor: Executor = (
        SingleThreadedExecutor() if threads == 1 else MultiThreadedExecutor(threads)
    )
    try:
        try:
            node = make_node()
            refuse_undeclared(node)
        except SoftarmError as error:
            return report_error(Path(sys.argv[0]).name, error)
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok() and not getattr(node, "finished", False):
            executor.spin_once(timeout_sec=_SPIN_PERIOD_S)
        return int(getattr(node, "exit_code", 0))
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
