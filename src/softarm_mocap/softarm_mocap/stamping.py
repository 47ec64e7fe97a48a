"""Stamping mocap poses with the server's time, mapped onto the node's clock.

A VRPN header carries the server's wall-clock time, which is not synchronized
with ours. Arrival time is easy but bunches up when reads batch several
reports. The server's time keeps the true spacing; to put it on our clock we
estimate the offset ``arrival - server`` as its minimum over a sliding window:
the least-delayed report bounds the true offset best, the window follows slow
drift, and a stamp is never later than its arrival.

A stalled process (or a congested link) delivers a backlog of reports late, all at
once. Arrival stamps then give a whole burst one time; here the late reports keep
their server spacing, stamped with the offset from before the stall. So a report
much later than the minimum (``jump_s``) neither moves the estimate nor ages it out
of the window (nor does the tail of the backlog: the minimum ages out only for a report
within ``drift_s`` of it); only when reports stay that late for ``persist_s`` of arrival time
(our clock stepped forward) does the estimate start over. A server clock that steps
back starts it over at once, and so does a report more than ``jump_s`` earlier than
the minimum allows (our clock stepped back, or the server's forward): either way the
stamps jump, and the restart says why.
"""

from __future__ import annotations

from collections import deque


class ServerClockOffset:
    """A running minimum of ``arrival_ns - server_ns`` over the last ``window_s`` seconds.

    A report more than ``jump_s`` later than the minimum is a backlog: stamped with the
    current minimum. Reports that late for ``persist_s`` of arrival time, or a server
    clock going back, start the estimate over.
    """

    def __init__(
        self,
        window_s: float = 10.0,
        jump_s: float = 1.0,
        persist_s: float = 2.0,
        drift_s: float = 0.005,
    ):
        if window_s <= 0 or jump_s <= 0 or persist_s <= 0:
            raise ValueError(
                f"window_s, jump_s and persist_s must be positive, got {window_s}, {jump_s}, "
                f"{persist_s}"
            )
        self._window_ns = int(window_s * 1e9)
        self._jump_ns = int(jump_s * 1e9)
        self._persist_ns = int(persist_s * 1e9)
        self._drift_ns = int(drift_s * 1e9)
        # (server_ns, offset_ns) with increasing offsets: the front is the minimum.
        self._samples: deque[tuple[int, int]] = deque()
        # Arrival time since when every report has been late (None: not late).
        self._late_since_ns: int | None = None
        #: Times the estimate started over on its own (not ``reset``), and the last reason:
        #: the stamps jump there, so the node says so.
        self.restarts = 0
        self.last_restart = ""

    @property
    def offset_ns(self) -> int | None:
        """The current estimate, or None before the first sample."""
        return self._samples[0][1] if self._samples else None

    def reset(self) -> None:
        """Forget every sample (call it when the connection to the server is new)."""
        self._samples.clear()
        self._late_since_ns = None

    def stamp(self, server_ns: int, arrival_ns: int) -> int:
        """Add one sample and return the stamp of ``server_ns`` on the arrival clock."""
        offset = arrival_ns - server_ns
        samples = self._samples
        if samples and server_ns < samples[-1][0]:
            back_s = (samples[-1][0] - server_ns) / 1e9
            self._restart(f"the server's clock went back {back_s:.3f} s")
        elif samples and samples[0][1] - offset > self._jump_ns:
            early_s = (samples[0][1] - offset) / 1e9
            self._restart(
                f"a report arrived {early_s:.3f} s earlier than the least delay allows "
                "(our clock stepped back, or the server's forward)"
            )
        late = bool(samples) and offset - samples[0][1] > self._jump_ns
        if not late:
            self._late_since_ns = None
        elif self._late_since_ns is None:
            self._late_since_ns = arrival_ns
        elif arrival_ns - self._late_since_ns > self._persist_ns:
            late_s = (offset - samples[0][1]) / 1e9
            self._restart(
                f"reports stayed {late_s:.3f} s later than the least delay for "
                f"{self._persist_ns / 1e9:g} s (a clock step, or a backlog that does not drain)"
            )
            late = False
        while samples and samples[-1][1] >= offset:
            samples.pop()
        samples.append((server_ns, offset))
        while len(samples) > 1 and self._expired(server_ns, late):
            samples.popleft()
        return server_ns + samples[0][1]

    def _restart(self, reason: str) -> None:
        self.reset()
        self.restarts += 1
        self.last_restart = reason

    def _expired(self, server_ns: int, late: bool) -> bool:
        """Whether the minimum at the front has aged out of the window.

        It ages out only for a successor within ``drift_s`` of it (clock drift), or after
        three windows: the tail of a backlog must not replace it.
        """
        (front_ns, front), (_, successor) = self._samples[0], self._samples[1]
        age = server_ns - front_ns
        if age > 3 * self._window_ns:
            return True
        return not late and age > self._window_ns and successor - front <= self._drift_ns
