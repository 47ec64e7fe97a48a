"""The ROS graph as the CLI sees it: discovery until settled, ``softarm node list``.

There is no discovery daemon here, so each command watches the graph until it
has not changed for ``SETTLE_S`` after at least ``MIN_DISCOVERY_S``, or its
``spin_time_s`` has passed.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO, TypeVar

from softarm_common.ros.command import CommandNode

T = TypeVar("T")

#: The graph is taken as discovered once it has not changed for this long...
SETTLE_S = 1.0
#: ... and at least this long after start: a participant that missed another's first
#: announcements finds it at its next periodic one (Fast DDS announces every 3 s; seen
#: here up to 2.4 s late), plus a margin for a loaded machine.
MIN_DISCOVERY_S = 3.5


def settled(ros: CommandNode, query: Callable[[], T], spin_time_s: float) -> T:
    """``query()``'s answer once the graph has settled (or ``spin_time_s`` has passed)."""
    began = time.monotonic()
    seen = query()
    changed = began
    while not ros.stop.is_set():
        now = time.monotonic()
        if now - began >= spin_time_s:
            break
        if now - began >= MIN_DISCOVERY_S and now - changed >= SETTLE_S:
            break
        ros.spin(0.05)
        current = query()
        if current != seen:
            seen, changed = current, time.monotonic()
    return seen


def node_names(ros: CommandNode) -> list[str]:
    """Fully qualified names of the nodes discovered now, this command's own left out."""
    own = ros.node.get_fully_qualified_name()
    return sorted(n for n in set(ros.node.get_fully_qualified_node_names()) if n != own)


def list_nodes(ros: CommandNode, spin_time_s: float, out: TextIO = sys.stdout) -> int:
    """Print the fully qualified name of every node on the graph, one per line."""
    for name in settled(ros, lambda: node_names(ros), spin_time_s):
        print(name, file=out)
    return 0
