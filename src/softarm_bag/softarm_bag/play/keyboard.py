"""Single key presses from a terminal, without waiting for Enter, and waiting on them.

When stdin is a TTY it is put in cbreak mode (keys arrive one by one, Ctrl-C
still signals) and restored on exit; otherwise no key ever arrives and
``wait`` simply sleeps. No rclpy in this module.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import time
import tty
from types import TracebackType
from typing import TextIO


class Keyboard:
    """Context manager giving the keys pressed so far; ``enabled`` only on a TTY."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self._stream = stream if stream is not None else sys.stdin
        try:
            self._fd = self._stream.fileno()
            self.enabled = os.isatty(self._fd)
        except (AttributeError, ValueError, OSError):
            self._fd = -1
            self.enabled = False
        self._saved: list | None = None

    def __enter__(self) -> Keyboard:
        if self.enabled:
            self._saved = termios.tcgetattr(self._fd)
            tty.setcbreak(self._fd)
        return self

    def __exit__(
        self,
        _type: type[BaseException] | None,
        _value: BaseException | None,
        _tb: TracebackType | None,
    ) -> None:
        if self._saved is not None:
            termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
            self._saved = None

    def wait(self, timeout_s: float) -> str:
        """Wait up to ``timeout_s`` for key presses; return the keys (empty if none)."""
        if timeout_s <= 0 and not self.enabled:
            return ""
        if not self.enabled:
            time.sleep(timeout_s)
            return ""
        ready, _, _ = select.select([self._fd], [], [], max(0.0, timeout_s))
        if not ready:
            return ""
        return os.read(self._fd, 64).decode(errors="replace")
