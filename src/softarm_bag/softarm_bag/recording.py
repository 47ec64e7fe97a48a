"""The recorder's logic without ROS: queueing, the writer thread, loss counting.

The subscription callback only calls ``Recording.push`` (an append to a
deque); a writer thread drains the deque into a ``BagWriter``, closes the open chunk
every ``flush_s`` seconds and stops at ``close()`` only once every queued message
is written. Losses are counted per topic from gaps in the publishers'
publication sequence numbers (``LossCounter``); messages taken topic by topic
in batches are put back in the order they arrived (``ArrivalOrder``). A bag the user
did not name gets a name of its start time that no bag in its directory has
(``default_bag_name``).
"""

from __future__ import annotations

import bisect
import json
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from softarm_bag import LOST_MESSAGES_KEY, BagError, BagMetadata, BagWriter, TopicInfo

#: How long the writer thread sleeps when the queue is empty: the recorder's take timer
#: fills it once every ``take_period_s`` (20 ms), so a shorter sleep mostly wakes to nothing.
_IDLE_S = 0.02

#: A message taken off a subscription: its receive time (ns), topic, bytes and info.
Taken = tuple[int, str, bytes, dict[str, int]]


def default_bag_name(directory: Path, utc_s: float | None = None) -> str:
    """``softarm_<UTC time>``, with ``_2``, ``_3``... if a bag of that second is there.

    A recorder restarted, or a second one started, within the same second must not
    fail on the first one's bag.
    """
    stem = time.strftime("softarm_%Y%m%d_%H%M%S", time.gmtime(utc_s))
    name, count = stem, 1
    while (directory / name).exists():
        count += 1
        name = f"{stem}_{count}"
    return name


def _received(taken: Taken) -> int:
    return taken[0]


class ArrivalOrder:
    """Batches of messages taken topic by topic, released in the order they arrived.

    A take that begins at time ``b`` holds every message that arrived before ``b``
    (they were waiting), and some that arrived during the take. Every later take's
    messages arrived after ``b``; so the ones before ``b`` go out now, sorted, and
    the rest are held to sort among the next take's. Log times never go back.
    """

    def __init__(self) -> None:
        self._held: list[Taken] = []

    def release(self, taken: list[Taken], began_ns: int | None) -> list[Taken]:
        """Add one take (begun at ``began_ns``); the messages due, oldest first.

        ``began_ns`` None: the last take, so every message is due.
        """
        batch = self._held + taken
        batch.sort(key=_received)
        due = len(batch)
        if began_ns is not None:
            due = bisect.bisect_left(batch, began_ns, key=_received)
        self._held = batch[due:]
        return batch[:due]


class LossCounter:
    """Messages lost on one topic, from gaps in publication sequence numbers.

    A topic may have several publishers, each numbering its messages from 1, and a
    message does not say which publisher sent it. Each publisher is a *stream*: a
    message continues the stream whose last number is the largest below its own,
    and the numbers skipped are lost. A number no stream is below starts a new
    stream (a publisher appeared). Sequence number 0 means the middleware gives none.
    """

    def __init__(self) -> None:
        self.lost = 0
        self._streams: list[int] = []

    def observe(self, sequence: int, publishers: int) -> int:
        """Account for one received message; return how many it shows were lost."""
        if sequence <= 0:
            return 0
        below = [i for i, last in enumerate(self._streams) if last < sequence]
        if not below:
            self._streams.append(sequence)
            while len(self._streams) > max(publishers, 1):
                self._streams.pop(0)
            return 0
        best = max(below, key=lambda i: self._streams[i])
        gap = sequence - self._streams[best] - 1
        self._streams[best] = sequence
        self.lost += gap
        return gap


@dataclass
class TopicStats:
    """What one topic's subscription received."""

    messages: int = 0
    bytes: int = 0
    losses: LossCounter = field(default_factory=LossCounter)


class Recording:
    """A bag being recorded: ``push`` from callbacks, a thread writing, ``close`` to finish."""

    def __init__(self, writer: BagWriter, flush_s: float = 1.0) -> None:
        self.writer = writer
        self.flush_s = flush_s
        self.stats: dict[str, TopicStats] = {}
        self.error: BagError | None = None
        self.written = 0
        self._queue: deque[TopicInfo | tuple[str, bytes, int, int, int]] = deque()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._closed = False
        self._thread.start()

    @property
    def queued(self) -> int:
        """Messages received but not yet written."""
        return len(self._queue)

    @property
    def lost(self) -> dict[str, int]:
        """Messages lost per topic (publication sequence gaps)."""
        # A snapshot: the writer thread reads it while a callback may add a topic.
        return {name: s.losses.lost for name, s in list(self.stats.items())}

    def add_topic(self, topic: TopicInfo) -> None:
        """Start recording ``topic`` (registered in the bag before its first message)."""
        self.stats.setdefault(topic.name, TopicStats())
        self._queue.append(topic)

    def push(
        self,
        topic: str,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int,
        *,
        sequence: int = 0,
        publishers: int = 1,
    ) -> None:
        """Queue one received message (called from the subscription callback)."""
        stats = self.stats[topic]
        stats.messages += 1
        stats.bytes += len(data)
        stats.losses.observe(sequence, publishers)
        self._queue.append((topic, data, log_time_ns, publish_time_ns, sequence))

    def _run(self) -> None:
        last_flush = time.monotonic()
        try:
            while True:
                stopping = self._stop.is_set()
                self._drain()
                now = time.monotonic()
                if now - last_flush >= self.flush_s:
                    self._note_losses()
                    self.writer.flush()
                    last_flush = now
                if stopping:
                    return
                if not self._queue:
                    self._stop.wait(_IDLE_S)
        except BagError as error:
            self.error = error
        except Exception as error:  # any other: the thread ends, so the recorder must know
            self.error = BagError(f"the bag writer failed: {type(error).__name__}: {error}")
            self.error.__cause__ = error

    def _drain(self) -> None:
        queue, writer = self._queue, self.writer
        while queue:
            item = queue.popleft()
            if isinstance(item, TopicInfo):
                writer.add_topic(item)
            else:
                writer.write(item[0], item[1], item[2], item[3], item[4])
                self.written += 1

    def close(self, custom_data: dict[str, str] | None = None) -> BagMetadata:
        """Write every queued message, then finish the bag; return its metadata.

        Raises the ``BagError`` that stopped the writer thread, if one did.
        """
        if self._closed:
            return self.writer.metadata
        self._closed = True
        self._stop.set()
        self._thread.join()
        if self.error is not None:
            raise self.error
        self.writer.custom_data.update(custom_data or {})
        self._note_losses()
        return self.writer.close()

    def _note_losses(self) -> None:
        """Keep the loss counts in ``custom_data``, so each split's metadata has them."""
        self.writer.custom_data[LOST_MESSAGES_KEY] = json.dumps(self.lost, sort_keys=True)
