"""Following a tracked body (a handover), without ROS: one filtered target per period.

The body's position in ``softarm_base`` plus the step's offset is projected into the
workspace the model was trained on (``Workspace.project``), then the target moves
towards it by at most ``max_step_m`` a period (a hand moves faster than the arm
should), and not at all for a change below ``dead_band_m`` (mocap noise and a
trembling hand must not make the arm chase). Without a body position (the body is
lost: no fresh pose) the target holds where it is, and ``FollowUpdate`` says whether
the loss or the return is new, so the node says it once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm_common.errors import ConfigError
from softarm_ik.control.trajectories import Workspace


@dataclass(frozen=True)
class FollowUpdate:
    """One period of following: the target and what happened to it."""

    target_m: np.ndarray
    #: The target moved this period (False: held by the dead band or a loss).
    moved: bool = False
    #: The rate limit cut the move short.
    limited: bool = False
    #: The body's position was outside the workspace: the target is its projection.
    projected: bool = False
    #: No fresh body pose: the target holds.
    lost: bool = False
    #: The loss began this period.
    newly_lost: bool = False
    #: The body came back this period.
    recovered: bool = False


class FollowFilter:
    """Turns body positions into a workspace target: projected, rate-limited, dead-banded."""

    def __init__(self, workspace: Workspace, *, max_step_m: float, dead_band_m: float) -> None:
        if not max_step_m > 0.0:
            raise ConfigError(f"max_step_m must be above 0 m, got {max_step_m}")
        if not 0.0 <= dead_band_m < max_step_m:
            raise ConfigError(
                f"dead_band_m must be in [0, max_step_m {max_step_m}), got {dead_band_m}"
            )
        self.workspace = workspace
        self.max_step_m = max_step_m
        self.dead_band_m = dead_band_m
        self.target_m: np.ndarray | None = None
        self.lost = False

    def reset(self, target_m: np.ndarray | None) -> None:
        """Start following from ``target_m`` (the target in effect; None: jump to the body)."""
        self.target_m = None if target_m is None else np.asarray(target_m, dtype=float)
        self.lost = False

    def update(self, body_m: np.ndarray | None, offset_m: np.ndarray) -> FollowUpdate | None:
        """The next target from the body's position (None: lost); None before any target."""
        if body_m is None:
            newly = not self.lost
            self.lost = True
            if self.target_m is None:
                return None
            return FollowUpdate(self.target_m, lost=True, newly_lost=newly)
        recovered, self.lost = self.lost, False
        goal, inside = self.workspace.project(np.asarray(body_m, dtype=float) + offset_m)
        if self.target_m is None:
            self.target_m = goal
            return FollowUpdate(goal, moved=True, projected=not inside, recovered=recovered)
        delta = goal - self.target_m
        distance = float(np.linalg.norm(delta))
        if distance < self.dead_band_m:
            return FollowUpdate(self.target_m, projected=not inside, recovered=recovered)
        limited = distance > self.max_step_m
        step = delta * (self.max_step_m / distance) if limited else delta
        # A chord of the curved sheet may leave it: keep the target reachable. The
        # projection can lengthen the step by a hair; the limit holds over it.
        target, _ = self.workspace.project(self.target_m + step)
        moved = target - self.target_m
        length = float(np.linalg.norm(moved))
        if length > self.max_step_m:
            target = self.target_m + moved * (self.max_step_m / length)
        self.target_m = target
        return FollowUpdate(
            target, moved=True, limited=limited, projected=not inside, recovered=recovered
        )
