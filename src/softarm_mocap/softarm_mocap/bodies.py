"""What the mocap node knows about each tracked body, without ROS.

``BodyTracker`` takes raw tracker reports (server units, server up axis),
drops the unusable ones with a counted reason, turns the rest into world
poses, computes the tip's pose in ``softarm_base`` (from the base body's latest
fresh pose, or a fixed base transform), and notices bodies that went silent.
The node only wires this to the VRPN client, topics and diagnostics.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from softarm_common.errors import ConfigError
from softarm_mocap.frames import Pose, WorldFrame, invalid_reason, tip_in_base
from softarm_mocap.vrpn.codec import sender_name

#: The rigid body names mocap_node expects unless told otherwise (also the fake hardware's).
DEFAULT_TIP_BODY = "arm_tip"
DEFAULT_BASE_BODY = "arm_base"
#: A world position farther than this from the origin suggests the units are wrong.
IMPLAUSIBLE_DISTANCE_M = 50.0
#: Default bound on the tip's distance from the base (m): generous for this arm (two
#: 0.15 m segments, 0.34 m at full extension), far short of a pose in the wrong units.
DEFAULT_MAX_REACH_M = 1.0
#: Names a log line lists before "and N more".
LISTED_NAMES = 5


def name_list(names: Sequence[str], limit: int = LISTED_NAMES) -> str:
    """``names`` joined for a log line: at most ``limit`` of them, then "and N more"."""
    names = list(names)
    if not names:
        return "none"
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


@dataclass
class BodyState:
    """One body's counters, latest pose and freshness."""

    name: str
    received: int = 0
    valid: int = 0
    #: Reports dropped, by reason (``sentinel``, ``nan``, ``zero_quaternion``, ...).
    dropped: dict[str, int] = field(default_factory=dict)
    #: How many times the body went stale (no valid pose within the timeout).
    stale_events: int = 0
    stale: bool = False
    last_valid_s: float | None = None
    last_reason: str = ""
    pose: Pose | None = None
    _rate_mark: tuple[float, int] | None = None

    @property
    def dropped_total(self) -> int:
        """Reports dropped for any reason."""
        return sum(self.dropped.values())

    def drop(self, reason: str) -> None:
        """Count one report dropped for ``reason``."""
        self.dropped[reason] = self.dropped.get(reason, 0) + 1
        self.last_reason = reason

    def rate_hz(self, now_s: float) -> float | None:
        """Valid poses per second since the previous call (None on the first call)."""
        mark, self._rate_mark = self._rate_mark, (now_s, self.valid)
        if mark is None or now_s <= mark[0]:
            return None
        return (self.valid - mark[1]) / (now_s - mark[0])


class Update(NamedTuple):
    """What one report gives: the body's world pose and, for the tip, its pose in the base."""

    body: str
    world: Pose | None
    tip: Pose | None
    #: True when this pose ends a stale period of the body.
    recovered: bool = False


class BodyTracker:
    """Per-body state of the mocap stream; times are seconds on a monotonic clock.

    ``base_body`` empty means the base is not tracked and ``base_transform``
    (the pose of ``softarm_base`` in the Z-up world, metres) is used instead. A tip
    farther than ``max_reach_m`` from the base gives no tip pose (counted in
    ``tip_out_of_reach``): no arm reaches there.
    """

    def __init__(
        self,
        frame: WorldFrame,
        tip_body: str,
        base_body: str = "",
        base_transform: Pose | None = None,
        stale_timeout_s: float = 0.5,
        *,
        max_reach_m: float = DEFAULT_MAX_REACH_M,
    ) -> None:
        if not tip_body:
            raise ConfigError("tip_body (the tip's rigid body / tracker name) must be set")
        self.frame = frame
        self.tip_body = sender_name(tip_body)
        self.base_body = sender_name(base_body) if base_body else ""
        if self.base_body == self.tip_body:
            raise ConfigError(f"tip_body and base_body are both {self.tip_body!r}")
        self.base_transform = base_transform or Pose.identity()
        self.stale_timeout_s = stale_timeout_s
        if not max_reach_m > 0:
            raise ConfigError(f"max_reach_m must be above 0 m, got {max_reach_m}")
        self.max_reach_m = max_reach_m
        self.bodies: dict[str, BodyState] = {}
        #: Tip reports that gave no tip pose because the base body had no fresh pose.
        self.tip_without_base = 0
        #: Tip poses dropped because the tip was farther than ``max_reach_m`` from the base.
        self.tip_out_of_reach = 0
        #: The farthest such tip position (in the base frame), for the log.
        self.farthest_tip: np.ndarray | None = None
        #: Reports of sensors other than 0 (a body is its tracker's sensor 0).
        self.other_sensors = 0
        #: Set once a world position is implausibly far: position_scale is probably wrong.
        self.implausible_position: np.ndarray | None = None

    @property
    def required(self) -> tuple[str, ...]:
        """The bodies a tip pose needs."""
        return (self.tip_body, self.base_body) if self.base_body else (self.tip_body,)

    def body(self, name: str) -> BodyState:
        """The state of body ``name`` (created on first use)."""
        state = self.bodies.get(name)
        if state is None:
            state = self.bodies[name] = BodyState(name)
        return state

    def update(
        self,
        sender: str,
        sensor: int,
        position: Sequence[float],
        orientation_xyzw: Sequence[float],
        now_s: float,
    ) -> Update | None:
        """Take one report; None when it is not a body's pose (another sensor)."""
        if sensor != 0:
            self.other_sensors += 1
            return None
        state = self.body(sender)
        state.received += 1
        reason = invalid_reason(position, orientation_xyzw)
        if reason is not None:
            state.drop(reason)
            return Update(sender, None, None)
        world = self.frame.world_pose(position, orientation_xyzw)
        if self.implausible_position is None and _length(world.position) > IMPLAUSIBLE_DISTANCE_M:
            self.implausible_position = world.position
        recovered = state.stale
        state.valid += 1
        state.pose = world
        state.last_valid_s = now_s
        state.stale = False
        tip = self._tip(world, now_s) if sender == self.tip_body else None
        return Update(sender, world, tip, recovered)

    def _tip(self, tip_world: Pose, now_s: float) -> Pose | None:
        """The tip in the base frame, or None (counted by reason).

        None without a fresh base pose, or when the tip is farther than
        ``max_reach_m`` from the base: no arm reaches there (wrong units, a mislabelled
        body, or a server sending nonsense), so it is never published as the tip.
        """
        if not self.base_body:
            tip = tip_in_base(self.base_transform, tip_world)
        else:
            base = self.bodies.get(self.base_body)
            if base is None or base.pose is None or not self._fresh(base, now_s):
                self.tip_without_base += 1
                return None
            tip = tip_in_base(base.pose, tip_world)
        distance = _length(tip.position)
        if not distance <= self.max_reach_m:
            self.tip_out_of_reach += 1
            far = self.farthest_tip
            if far is None or distance > _length(far):
                self.farthest_tip = np.array(tip.position)
            return None
        return tip

    def _fresh(self, state: BodyState, now_s: float) -> bool:
        return (
            state.last_valid_s is not None and now_s - state.last_valid_s <= self.stale_timeout_s
        )

    def newly_stale(self, now_s: float, since_s: float) -> list[BodyState]:
        """Bodies that just went stale: required ones, or any seen before; counted once each.

        ``since_s`` is when watching started: a required body never heard from
        becomes stale ``stale_timeout_s`` after it.
        """
        names = list(dict.fromkeys([*self.required, *self.bodies]))
        stale = []
        for name in names:
            state = self.body(name)
            last = state.last_valid_s if state.last_valid_s is not None else since_s
            if not state.stale and now_s - last > self.stale_timeout_s:
                state.stale = True
                state.stale_events += 1
                stale.append(state)
        return stale


def _length(vector: np.ndarray) -> float:
    """The Euclidean length of a 3-vector (``np.linalg.norm`` costs more than the sum)."""
    return math.sqrt(float(vector @ vector))


def topic_token(name: str) -> str:
    """A tracker name made into one valid ROS topic name token (``Tip-1`` -> ``Tip_1``)."""
    token = re.sub(r"[^A-Za-z0-9_]", "_", name)
    return token if token[:1].isalpha() else "b_" + token
