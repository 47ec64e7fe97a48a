"""Helpers for multi-node tests: real node processes and an in-test probe node.

``NodeProcess`` starts an installed executable (or a script) as its own process
with ``--ros-args``, stops it with SIGINT and keeps its log. ``Probe`` is an
rclpy node in the test process, spun on a background thread, that publishes,
subscribes and calls services with timeouts, so a test waits on real messages
and never on sleeps alone.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile

from softarm_common.launching import find_executable, node_command, write_params_file

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / "install"


def executable(package: str, name: str) -> Path:
    """Return where colcon installed ``name`` of ``package`` in this checkout."""
    return find_executable(package, name, prefixes=[INSTALL / package])


class NodeProcess:
    """A node running in its own process, with its output kept in a log file."""

    def __init__(
        self,
        command: list[str],
        *,
        params: Mapping[str, Any] | None = None,
        remap: Mapping[str, str] | None = None,
        name: str | None = None,
        namespace: str | None = None,
        log_dir: Path,
        env: Mapping[str, str] | None = None,
    ) -> None:
        self.label = name or Path(command[-1]).name
        self.log_path = log_dir / f"{self.label}-{time.monotonic_ns()}.log"
        params_file = None
        if params:
            params_file = write_params_file(
                log_dir / f"{self.label}-{time.monotonic_ns()}.yaml", params
            )
        self.command = node_command(
            command, namespace=namespace, name=name, remap=remap, params_file=params_file
        )
        self._log = self.log_path.open("wb")
        self.process = subprocess.Popen(
            self.command,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, **(env or {}), "PYTHONUNBUFFERED": "1"},
            start_new_session=True,
        )

    @property
    def pid(self) -> int:
        """The process id."""
        return self.process.pid

    def alive(self) -> bool:
        """True while the process runs."""
        return self.process.poll() is None

    def send(self, signum: int) -> None:
        """Send ``signum`` to the process."""
        if self.alive():
            self.process.send_signal(signum)

    def stop(self, signum: int = signal.SIGINT, timeout: float = 15.0) -> int:
        """Signal the process, wait for it, and return its exit code (kill on timeout)."""
        self.send(signum)
        try:
            code = self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            code = self.process.wait(5)
        self._log.close()
        return code

    def wait(self, timeout: float) -> int:
        """Wait for the process to exit by itself and return its exit code."""
        return self.process.wait(timeout)

    def log(self) -> str:
        """Everything the process printed so far."""
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def wait_for_log(self, text: str, timeout: float = 20.0) -> str:
        """Wait until ``text`` appears in the log; return the log."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            log = self.log()
            if text in log:
                return log
            if not self.alive():
                break
            time.sleep(0.05)
        raise AssertionError(f"{self.label}: {text!r} not in log after {timeout} s:\n{self.log()}")


class Launcher:
    """Starts node processes for one test and stops every one of them afterwards."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.processes: list[NodeProcess] = []

    def node(self, package: str, name: str, *args: str, **kwargs: Any) -> NodeProcess:
        """Start the installed executable ``name`` of ``package``."""
        return self.command([str(executable(package, name)), *args], **kwargs)

    def script(self, path: Path | str, *args: str, **kwargs: Any) -> NodeProcess:
        """Start a Python script (a test node) with this interpreter."""
        return self.command([sys.executable, str(path), *args], **kwargs)

    def command(self, command: list[str], **kwargs: Any) -> NodeProcess:
        """Start any command as a node process."""
        process = NodeProcess(command, log_dir=self.log_dir, **kwargs)
        self.processes.append(process)
        return process

    def stop_all(self) -> None:
        """Stop every process still running, newest first."""
        for process in reversed(self.processes):
            if process.alive() or not process._log.closed:
                process.stop()

    def logs(self) -> str:
        """Every process's log, labelled."""
        return "\n".join(
            f"----- {p.label} ({' '.join(p.command)})\n{p.log()}" for p in self.processes
        )


def mocap_node_on(launch: Launcher, server: Any, **params: Any) -> NodeProcess:
    """``mocap_node`` in ``/softarm`` on ``server`` (a ``VrpnServer``), once it connected.

    Tip alone with a fixed base unless ``params`` name a base body.
    """
    node = launch.node(
        "softarm_mocap",
        "mocap_node",
        params={"port": server.port, "base_body": "", **params},
        namespace="/softarm",
    )
    assert server.wait_for_clients(1, timeout=20), node.log()
    return node


class MessageQueue:
    """Messages received on one subscription, in order, with waiting."""

    def __init__(self) -> None:
        self.messages: list[Any] = []
        self._cond = threading.Condition()

    def _push(self, message: Any) -> None:
        with self._cond:
            self.messages.append(message)
            self._cond.notify_all()

    def wait_for(
        self,
        predicate: Callable[[Any], bool] = lambda _m: True,
        timeout: float = 20.0,
        *,
        count: int = 1,
    ) -> list[Any]:
        """Wait until ``count`` received messages satisfy ``predicate``; return them."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                hits = [m for m in self.messages if predicate(m)]
                if len(hits) >= count:
                    return hits
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(
                        f"{len(hits)} of {count} matching messages after {timeout} s "
                        f"({len(self.messages)} received)"
                    )
                self._cond.wait(left)

    def wait(
        self, predicate: Callable[[Any], bool] = lambda _m: True, timeout: float = 20.0
    ) -> Any:
        """Wait for one message satisfying ``predicate`` and return it."""
        return self.wait_for(predicate, timeout)[-1]

    def clear(self) -> None:
        """Forget what was received."""
        with self._cond:
            self.messages.clear()


class Probe:
    """An rclpy node in the test process, spinning in the background, with its own context."""

    def __init__(self, name: str = "test_probe") -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:
                if self.context.ok():
                    raise

    def subscribe(
        self, msg_type: type, topic: str, qos: QoSProfile | int = 10, **kwargs: Any
    ) -> MessageQueue:
        """Subscribe ``topic``; every message lands in the returned queue."""
        queue = MessageQueue()
        self.node.create_subscription(msg_type, topic, queue._push, qos, **kwargs)
        return queue

    def publisher(self, msg_type: type, topic: str, qos: QoSProfile | int = 10) -> Any:
        """Create a publisher on ``topic``."""
        return self.node.create_publisher(msg_type, topic, qos)

    def wait_for_subscribers(self, publisher: Any, count: int = 1, timeout: float = 20.0) -> None:
        """Wait until ``publisher`` is matched with ``count`` subscriptions."""
        deadline = time.monotonic() + timeout
        while publisher.get_subscription_count() < count:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no subscriber on {publisher.topic_name}")
            time.sleep(0.02)

    def call(self, srv_type: type, name: str, request: Any, timeout: float = 20.0) -> Any:
        """Call a service, waiting for it to appear, and return the response."""
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise TimeoutError(f"service {name} did not appear in {timeout} s")
            future = client.call_async(request)
            deadline = time.monotonic() + timeout
            while not future.done():
                if time.monotonic() > deadline:
                    raise TimeoutError(f"service {name} did not answer in {timeout} s")
                time.sleep(0.01)
            return future.result()
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        """Stop spinning and shut the context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()
        self._thread.join(timeout=5)


def diag_values(array: DiagnosticArray) -> dict[str, str]:
    """Every key and value of a /diagnostics message, over all its statuses."""
    return {kv.key: kv.value for status in array.status for kv in status.values}


def wait_until(
    condition: Callable[[], bool], timeout: float = 20.0, what: str = "condition"
) -> None:
    """Poll ``condition`` until true, failing after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} not met after {timeout} s")
        time.sleep(0.02)


def fresh_log_dir(prefix: str) -> Path:
    """A new directory for one test's node logs."""
    return Path(tempfile.mkdtemp(prefix=f"softarm-{prefix}-"))


def loopback(addresses: Iterable[str]) -> bool:
    """True when every address is on this machine's loopback."""
    return all(a.startswith("127.") or a in ("::1", "localhost") for a in addresses)
