"""Task files: what the arm does, step by step, read and checked without ROS.

A task file is YAML::

    name: pick_and_place
    on_stop: release          # the effector rule when the task stops early: release | keep
    steps:
      - name: above_pick
        target: [0.05, 0.0, 0.27]      # softarm_base, m
        dwell: 2                       # periods measured at the target
      - name: pick
        relative_to: object            # a tracked body (bodies/object, or object_pose)
        offset: [0.0, 0.0, 0.01]       # m, softarm_base axes, added to the body's position
        dwell: 2
        action: grip                   # grip | release | none, once the dwell is over
      - name: hand_over
        follow: hand                   # the target follows the body every period
        offset: [0.0, 0.0, -0.02]
        dwell: 4
        action: release

Each step has exactly one of ``target`` (a fixed point), ``relative_to`` (the body's
position when the step starts, plus ``offset``) or ``follow`` (the body's position
every period, filtered by ``softarm_ik.tasks.follow``). Every mistake is a
``ConfigError`` naming the file and the step, so a task never starts half-checked.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from softarm_common.errors import ConfigError
from softarm_common.yamlfile import load_yaml

#: Effector actions a step may take once its dwell is over.
ACTIONS = ("grip", "release", "none")
#: What the effector does when a task stops before its end (fault or Ctrl-C).
STOP_RULES = ("release", "keep")
#: Longest dwell of a step, periods (an hour at 3 s).
MAX_DWELL = 1200
#: Farthest a target or offset may be from the base, m (far beyond this arm's reach:
#: a larger number is a unit mistake, millimetres written as metres).
MAX_DISTANCE_M = 2.0

_STEP_KEYS = {"name", "target", "relative_to", "follow", "offset", "dwell", "action"}
_TASK_KEYS = {"name", "on_stop", "steps"}


@dataclass(frozen=True)
class Step:
    """One step: where the tip goes, how long it stays, and what the effector does then."""

    name: str
    #: A fixed target in ``softarm_base``, m (None for a body-relative step).
    target_m: np.ndarray | None = None
    #: The body the target is taken from once at the step's start ('' for none).
    relative_to: str = ""
    #: The body the target follows every period ('' for none).
    follow: str = ""
    #: Added to the body's position, m, ``softarm_base`` axes.
    offset_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: Periods measured at the target before the action.
    dwell: int = 1
    #: ``grip``, ``release`` or ``none``.
    action: str = "none"

    @property
    def body(self) -> str:
        """The tracked body the step needs, or ''."""
        return self.relative_to or self.follow

    def describe(self) -> str:
        """The step in a few words, for logs and the report."""
        if self.target_m is not None:
            where = f"at {np.round(self.target_m, 4).tolist()} m"
        else:
            kind = "following" if self.follow else "at"
            where = f"{kind} {self.body} + {np.round(self.offset_m, 4).tolist()} m"
        action = "" if self.action == "none" else f", then {self.action}"
        return f"{self.name}: {where} for {self.dwell} periods{action}"


@dataclass(frozen=True)
class Task:
    """A checked task: its steps in order and the effector's stop rule."""

    name: str
    steps: tuple[Step, ...]
    on_stop: str = "release"
    source: str = ""

    @property
    def bodies(self) -> tuple[str, ...]:
        """Every tracked body a step needs, in first-use order."""
        return tuple(dict.fromkeys(s.body for s in self.steps if s.body))


def load_task(path: str | Path) -> Task:
    """Read and check a task file; ``ConfigError`` names the file and the step at fault."""
    file = Path(path)
    if not file.is_file():
        raise ConfigError(f"task file {file} does not exist")
    try:
        data = load_yaml(file.read_text())
    except yaml.YAMLError as error:
        raise ConfigError(f"{file}: not valid YAML: {error}") from None
    return parse_task(data, str(file))


def parse_task(data: Any, source: str = "<task>") -> Task:
    """Check a task document (as YAML loads it); ``source`` names it in errors."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: a task file is a mapping with 'steps', got {_kind(data)}")
    unknown = sorted(set(data) - _TASK_KEYS)
    if unknown:
        raise ConfigError(
            f"{source}: unknown key(s) {', '.join(map(str, unknown))}; "
            f"known: {', '.join(sorted(_TASK_KEYS))}"
        )
    on_stop = data.get("on_stop", "release")
    if on_stop not in STOP_RULES:
        raise ConfigError(f"{source}: on_stop is {on_stop!r}; allowed: {', '.join(STOP_RULES)}")
    steps = data.get("steps")
    if not isinstance(steps, list) or not steps:
        raise ConfigError(f"{source}: 'steps' must be a non-empty list of steps")
    parsed = tuple(_step(item, number, source) for number, item in enumerate(steps, start=1))
    names = [s.name for s in parsed]
    duplicate = next((n for n in names if names.count(n) > 1), None)
    if duplicate is not None:
        raise ConfigError(f"{source}: two steps are named {duplicate!r}: names must differ")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{source}: 'name' must be a non-empty string")
    return Task(name, parsed, on_stop, source)


def _step(item: Any, number: int, source: str) -> Step:
    where = f"{source}: step {number}"
    if not isinstance(item, Mapping):
        raise ConfigError(f"{where}: a step is a mapping, got {_kind(item)}")
    name = item.get("name", f"step_{number}")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{where}: 'name' must be a non-empty string")
    where = f"{where} ({name})"
    unknown = sorted(set(item) - _STEP_KEYS)
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {', '.join(map(str, unknown))}; "
            f"known: {', '.join(sorted(_STEP_KEYS))}"
        )
    kinds = [k for k in ("target", "relative_to", "follow") if k in item]
    if len(kinds) != 1:
        raise ConfigError(
            f"{where}: give exactly one of target, relative_to, follow (got "
            f"{', '.join(kinds) or 'none'})"
        )
    dwell = item.get("dwell", 1)
    if isinstance(dwell, bool) or not isinstance(dwell, int) or not 1 <= dwell <= MAX_DWELL:
        raise ConfigError(f"{where}: dwell must be a whole number of periods, 1 to {MAX_DWELL}")
    action = item.get("action", "none")
    action = "none" if action is None else action
    if action not in ACTIONS:
        raise ConfigError(f"{where}: action is {action!r}; allowed: {', '.join(ACTIONS)}")
    if kinds[0] == "target":
        if "offset" in item:
            raise ConfigError(f"{where}: 'offset' goes with relative_to or follow, not target")
        target = _vector(item["target"], f"{where}: target")
        return Step(name, target_m=target, dwell=dwell, action=action)
    body = item[kinds[0]]
    if not isinstance(body, str) or not body.strip():
        raise ConfigError(f"{where}: {kinds[0]} names a tracked body, got {body!r}")
    offset = _vector(item.get("offset", [0.0, 0.0, 0.0]), f"{where}: offset")
    return Step(name, **{kinds[0]: body.strip()}, offset_m=offset, dwell=dwell, action=action)


def _vector(value: Any, where: str) -> np.ndarray:
    """Three finite metres within ``MAX_DISTANCE_M``."""
    if not isinstance(value, list) or len(value) != 3:
        raise ConfigError(f"{where} must be [x, y, z] in metres, got {value!r}")
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise ConfigError(f"{where} must be three numbers (metres), got {value!r}")
    vector = np.asarray(value, dtype=float)
    if not all(math.isfinite(v) for v in vector):
        raise ConfigError(f"{where} has a non-finite coordinate: {value!r}")
    if float(np.linalg.norm(vector)) > MAX_DISTANCE_M:
        raise ConfigError(
            f"{where} {value!r} is over {MAX_DISTANCE_M} m from the base: metres, not mm?"
        )
    return vector


def _kind(value: Any) -> str:
    return type(value).__name__


def packaged_tasks() -> Path | None:
    """The folder of the tasks softarm_ik ships (None outside an install)."""
    try:
        return Path(get_package_share_directory("softarm_ik")) / "config" / "tasks"
    except PackageNotFoundError:
        return None


def find_task(name: str, packaged: Path | None) -> Path:
    """The task file ``name``: a path, or a file in ``packaged`` (``.yaml`` optional)."""
    if not name:
        raise ConfigError("parameter 'task' is empty: give a task file or a packaged task's name")
    given = Path(name)
    if given.is_file():
        return given
    if packaged is not None and "/" not in name:
        for candidate in (packaged / name, packaged / f"{name}.yaml"):
            if candidate.is_file():
                return candidate
    known = (
        sorted(p.stem for p in packaged.glob("*.yaml")) if packaged and packaged.is_dir() else []
    )
    raise ConfigError(
        f"task file {name} does not exist; packaged tasks: {', '.join(known) or 'none'}"
    )
