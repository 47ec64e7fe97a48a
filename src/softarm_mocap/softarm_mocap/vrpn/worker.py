"""The background thread that the VRPN client and server each run their socket on."""

from __future__ import annotations

import threading
from collections.abc import Callable


class Worker:
    """One named daemon thread, started once, stopped by setting ``stopping`` and joining."""

    def __init__(self, name: str) -> None:
        self.name = name
        #: Set when the thread should end; its loop waits on or checks it.
        self.stopping = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def alive(self) -> bool:
        """True while the thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def start(self, target: Callable[[], None]) -> None:
        """Run ``target`` on a new thread; raise if one was started and not stopped."""
        if self._thread is not None:
            raise RuntimeError(f"{self.name} already started")
        self.stopping.clear()
        self._thread = threading.Thread(target=target, name=self.name, daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Ask the thread to end and wait for it."""
        self.stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=timeout)
            self._thread = None
