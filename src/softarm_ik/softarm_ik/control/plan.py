"""What the inverse controller aims at, step by step: a mapped trajectory or a live target.

A trajectory plan is built once: the named path (or a path file) mapped onto the
workspace the model's campaign covered, run ``loops`` times, after
``lead_in_steps`` commands at its first point that bring the arm from rest to the
start (labelled ``lead_in``, not scored). Without a trajectory the plan follows the
``target`` topic: every step aims at the latest target received, and there is
nothing to do before the first one.
"""

from __future__ import annotations

import numpy as np

from softarm_common.errors import ConfigError
from softarm_ik.control.trajectories import (
    LEAD_IN,
    LEAD_IN_STEPS,
    Workspace,
    trajectory_targets,
)

#: Label of the steps when following the ``target`` topic.
FOLLOW = "target"
#: Label of the steps of a trajectory read from a path file (one with a '/' or '.').
PATH_FILE = "path_file"


class Plan:
    """The (label, target in metres) of every step; endless when following a target."""

    def __init__(self, name: str = "", steps: list[tuple[str, np.ndarray]] | None = None):
        if name and not steps:
            raise ConfigError(f"trajectory {name!r} has no steps to run")
        #: The trajectory parameter ('' when following the target topic).
        self.name = name
        self.steps = steps or []
        self._target: np.ndarray | None = None

    @classmethod
    def build(
        cls,
        trajectory: str,
        workspace: Workspace,
        *,
        n_steps: int = 40,
        loops: int = 1,
        fill: float = 0.6,
        lead_in_steps: int = LEAD_IN_STEPS,
    ) -> Plan:
        """The plan of ``trajectory`` (a name or a path file), or following for ''."""
        if not trajectory:
            return cls()
        if loops < 1 or lead_in_steps < 0:
            raise ConfigError(
                f"loops must be >= 1 and lead_in_steps >= 0, got {loops} and {lead_in_steps}"
            )
        _, targets = trajectory_targets(trajectory, workspace, n_steps, fill)
        # A path file is labelled as such unless its name is a bare word.
        label = trajectory if "/" not in trajectory and "." not in trajectory else PATH_FILE
        steps = [(LEAD_IN, targets[0])] * lead_in_steps
        steps += [(label, t) for t in np.tile(targets, (loops, 1))]
        return cls(trajectory, steps)

    @property
    def follows_target(self) -> bool:
        """Whether the steps aim at the ``target`` topic (no trajectory)."""
        return not self.steps

    @property
    def length(self) -> int | None:
        """Steps of the trajectory (None: following a target has no end)."""
        return len(self.steps) if self.steps else None

    @property
    def ready(self) -> bool:
        """Whether there is something to aim at (a trajectory, or a target received)."""
        return bool(self.steps) or self._target is not None

    def set_target(self, target_m: np.ndarray) -> bool:
        """Take a target from the topic; False (ignored) while a trajectory runs."""
        if self.steps:
            return False
        self._target = target_m
        return True

    def at(self, step: int) -> tuple[str, np.ndarray]:
        """The label and target of ``step``."""
        if self.steps:
            if not 0 <= step < len(self.steps):
                raise IndexError(f"step {step} is outside the plan's {len(self.steps)} steps")
            return self.steps[step]
        if self._target is None:
            raise ConfigError("no target received on the target topic yet")
        return FOLLOW, self._target

    def targets(self) -> list[np.ndarray]:
        """Every step's target, in order (the mapped path; empty when following)."""
        return [target for _, target in self.steps]

    def describe(self) -> str:
        """What the controller follows, for its start-up log line."""
        if self.steps:
            return f"trajectory {self.name} ({len(self.steps)} steps)"
        return "the target topic"
