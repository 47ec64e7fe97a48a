"""Running a node until it finishes or is signalled, then closing it while ROS still works.

rclpy's own signal handling shuts the context down before our code runs, so a
node could no longer publish its last state. Here SIGINT and SIGTERM only set
a flag; the loop ends, the node's ``close()`` runs (the valve bridge vents
there), and only then is the node destroyed and rclpy shut down.

The executor is each node's own choice, made from measurements
(``bench/bench_node_set.py``, ``bench/bench_recorder.py``; docs/results/benchmarks.md)
and overridable with the ``executor`` parameter every node takes: ``events``
(rclpy's C++ ``EventsExecutor``: far less Python per callback, for nodes that take
many messages), ``single`` (rclpy's ``SingleThreadedExecutor``), ``multi``
(``MultiThreadedExecutor``; this code base's callbacks are written for one thread
at a time, so only with a node's own callback groups). rclpy 7.1's EventsExecutor
fails (``SystemError``) on a callback that takes the message info, so a node with
such a callback lists the executors it can run under.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
from rclpy.executors import Executor, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from softarm_common.cli import report_error
from softarm_common.errors import SoftarmError
from softarm_common.ros.params import declare, refuse_undeclared
from softarm_common.ros.typesupport import without_interface_generator

#: How long the loop may block before it looks at the stop flag again.
_SPIN_PERIOD_S = 0.05
#: The executors a node can run under (the ``executor`` parameter's choices).
EXECUTORS = ("events", "single", "multi")
#: Threads of the ``multi`` executor.
_MULTI_THREADS = 2


def make_executor(kind: str) -> Executor:
    """A new executor of ``kind`` (one of ``EXECUTORS``)."""
    if kind == "events":
        return EventsExecutor()
    if kind == "single":
        return SingleThreadedExecutor()
    if kind == "multi":
        return MultiThreadedExecutor(_MULTI_THREADS)
    raise ValueError(f"executor {kind!r}: choose one of {', '.join(EXECUTORS)}")


def run_node(
    make_node: Callable[[], Node],
    args: Sequence[str] | None = None,
    *,
    executor: str = "single",
) -> int:
    """Create the node, spin it under ``executor``, close it; return the exit code.

    ``executor`` is the node's default; its ``executor`` parameter overrides it, among
    the node's ``executors`` attribute if it has one (the ones it can run under).

    The node may define ``start()``, ``close()``, ``finished`` (a bool property: true
    ends the loop) and ``exit_code`` (read after ``close()``, which may set it: a run
    stopped by a signal before its job was done). ``start()`` is where the node's
    effects on the world begin (a bag on disk, a device link, a service it calls); it
    runs once its parameters have passed (the executor, no undeclared override), so a
    node refused for a typo has opened nothing and is destroyed without ``close()``.
    ``close()`` runs once on the way out, ROS still up, for a node that started (one
    without ``start()`` starts in its constructor). A ``start()`` that raises leaves
    nothing open, as a constructor would.
    The node's message types load without the interface code generator
    (``softarm_common.ros.typesupport``). A ``SoftarmError`` while building the node
    is reported as one line (``<executable>: error: <message>``) and exit code 2, not
    a traceback: it is the user's configuration to fix (``softarm_common.cli``'s rule).
    """
    without_interface_generator()
    rclpy.init(
        args=list(args) if args is not None else sys.argv,
        signal_handler_options=SignalHandlerOptions.NO,
    )
    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    node: Node | None = None
    started = False
    spinner: Executor | None = None
    refused: int | None = None
    try:
        try:
            node = make_node()
            start = getattr(node, "start", None)
            started = start is None
            kind = declare(
                node,
                "executor",
                executor,
                "the executor that runs the node's callbacks (the node's default is measured)",
                choices=getattr(node, "executors", EXECUTORS),
            )
            refuse_undeclared(node)
            if start is not None:
                start()
                started = True
        except SoftarmError as error:
            refused = report_error(Path(sys.argv[0]).name, error)
        else:
            spinner = make_executor(kind)
            spinner.add_node(node)
            while not stop.is_set() and rclpy.ok() and not getattr(node, "finished", False):
                spinner.spin_once(timeout_sec=_SPIN_PERIOD_S)
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if started and close is not None:
                close()
            if spinner is not None:
                spinner.remove_node(node)
            node.destroy_node()
        if spinner is not None:
            spinner.shutdown()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    # Read after close(): a node interrupted before its job was done says so there.
    return refused if refused is not None else int(getattr(node, "exit_code", 0))
