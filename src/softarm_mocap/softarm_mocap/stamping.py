"""Stamping mocap poses with the server's time, mapped onto the node's clock.

A VRPN header carries the server's wall-clock time, which is not synchronized
with ours. Arrival time is easy but bunches up when reads batch several
reports. The server's time keeps the true spacing; to put it on our clock we
estimate the offset ``arrival - server`` as its minimum over a sliding window:
the least-delayed report bounds the true offset best, the window follows slow
drift, and a stamp is never later than its arrival.
"""

from __future__ import annotations

from collections import deque


class ServerClockOffset:
    """A running minimum of ``arrival_ns - server_ns`` over the last ``window_s`` seconds.

    A sample more than ``jump_s`` above the current minimum means the server's
    clock stepped back (or restarted): the estimate starts over from it.
    """

    def __init__(self, window_s: float = 10.0, jump_s: float = 1.0) -> None:
        if window_s <= 0 or jump_s <= 0:
            raise ValueError(f"window_s and jump_s must be positive, got {window_s}, {jump_s}")
        self._window_ns = int(window_s * 1e9)
        self._jump_ns = int(jump_s * 1e9)
        # (server_ns, offset_ns) with increasing offsets: the front is the minimum.
        self._samples: deque[tuple[int, int]] = deque()

    @property
    def offset_ns(self) -> int | None:
        """The current estimate, or None before the first sample."""
        return self._samples[0][1] if self._samples else None

    def reset(self) -> None:
        """Forget every sample (call it when the connection to the server is new)."""
        self._samples.clear()

    def stamp(self, server_ns: int, arrival_ns: int) -> int:
        """Add one sample and return the stamp of ``server_ns`` on the arrival clock."""
        offset = arrival_ns - server_ns
        samples = self._samples
        if samples and (offset - samples[0][1] > self._jump_ns or server_ns < samples[-1][0]):
            samples.clear()
        while samples and samples[-1][1] >= offset:
            samples.pop()
        samples.append((server_ns, offset))
        while server_ns - samples[0][0] > self._window_ns:
            samples.popleft()
        return server_ns + samples[0][1]
