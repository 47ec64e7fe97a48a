"""Whether a collection frame happened: the rules shared by the collector and the dataset.

A frame is one command held for a period: it starts at ``start_ns`` (the command's
stamp) and ends at ``end_ns`` (``min(start + period, next command)``). It *happened*,
and is a training row, only if all of these hold:

- its timestamps did not collapse: it lasted at least ``min_frame_fraction`` of the
  period, and no other pose carries its end pose's stamp (arrival stamps after a stall
  give a burst of poses one time);
- ``valve_state`` covers its settle window ``[start + settle_s, end)`` (no gap longer
  than ``max_state_gap_s``, counting from the window's start and to its end), and in
  every one of them the valves were enabled with
  status OK, the setpoint applied was the command (within ``tolerance_kpa``) and the
  measured pressure was the setpoint (within ``tolerance_kpa``; no reading is a miss);
- it has a valid tip pose stamped in ``(start, end]`` (the last one is the frame's end
  pose), no older than ``max_pose_age_s`` at ``end``.

The window is half-open at the end: a state stamped exactly at ``end`` belongs to the
instant the frame is measured, like a vent on shutdown after the last frame.

``judge`` checks one frame and returns ``None`` or a ``Verdict`` with a ``reason``
from ``REASONS`` and a detail line. The collector calls it on what it received, the
dataset on what the bag holds, so the two agree on the same messages. No ROS here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm_common.channels import N_CHANNELS
from softarm_common.errors import ConfigError

#: Why a frame did not happen, most basic first (a frame gets the first that applies).
REASONS: dict[str, str] = {
    "stamps_collapsed": "timestamps collapsed (frame too short, or poses sharing one stamp)",
    "valve_state_missing": "valve_state missing in the settle window (none, or a gap)",
    "valves_not_enabled": "valves vented or disabled in the settle window",
    "pressure_off_command": "pressure not at the command (beyond tolerance) in the settle window",
    "pose_missing": "no valid tip pose in the frame",
    "pose_stale": "end pose older than max_pose_age_s before the frame's end",
    "redone": "the collector judged the attempt failed and redid the frame",
    "not_recorded": "the recorder was not recording the campaign topics at the frame's end",
}

#: ``softarm_msgs/ValveState.status`` names, by value.
STATUS_NAMES = {0: "OK", 1: "VENTED_WATCHDOG", 2: "VENTED_COMMAND", 3: "DEVICE_ERROR", 4: "ESTOP"}

_NS = 1_000_000_000


@dataclass(frozen=True)
class FrameRules:
    """The thresholds of the rules (collector parameters and dataset options alike)."""

    #: From the command to the start of the settle window, s.
    settle_s: float = 1.5
    #: Largest |applied - command| and |measured - applied| in the settle window, kPa.
    tolerance_kpa: float = 15.0
    #: Oldest the end pose may be at the frame's end, s.
    max_pose_age_s: float = 1.0
    #: A frame shorter than this share of the period has collapsed stamps.
    min_frame_fraction: float = 0.5
    #: Longest gap in ``valve_state`` inside the settle window, s.
    max_state_gap_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("settle_s", "tolerance_kpa", "max_pose_age_s", "max_state_gap_s"):
            if not float(getattr(self, name)) >= 0.0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.min_frame_fraction <= 1.0:
            raise ConfigError(
                f"min_frame_fraction must be in [0, 1], got {self.min_frame_fraction}"
            )

    @property
    def settle_ns(self) -> int:
        """``settle_s`` in nanoseconds."""
        return round(self.settle_s * _NS)

    @property
    def max_pose_age_ns(self) -> int:
        """``max_pose_age_s`` in nanoseconds."""
        return round(self.max_pose_age_s * _NS)


@dataclass(frozen=True)
class Verdict:
    """Why a frame did not happen: a key of ``REASONS`` and a line with the evidence."""

    reason: str
    detail: str


@dataclass(frozen=True)
class ValveStates:
    """``valve_state`` messages as arrays, sorted by stamp (one row per message)."""

    stamp_ns: np.ndarray
    enabled: np.ndarray
    status: np.ndarray
    commanded_kpa: np.ndarray
    measured_kpa: np.ndarray

    @classmethod
    def of(
        cls, rows: list[tuple[int, bool, int, tuple[float, ...], tuple[float, ...]]]
    ) -> ValveStates:
        """Build from ``(stamp_ns, enabled, status, commanded, measured)`` rows, in any order."""
        return cls.from_arrays(
            np.array([r[0] for r in rows], dtype=np.int64),
            np.array([bool(r[1]) for r in rows], dtype=bool),
            np.array([int(r[2]) for r in rows], dtype=np.int64),
            np.array([r[3] for r in rows], dtype=float).reshape(-1, N_CHANNELS),
            np.array([r[4] for r in rows], dtype=float).reshape(-1, N_CHANNELS),
        )

    @classmethod
    def from_arrays(
        cls,
        stamp_ns: np.ndarray,
        enabled: np.ndarray,
        status: np.ndarray,
        commanded_kpa: np.ndarray,
        measured_kpa: np.ndarray,
    ) -> ValveStates:
        """Build from one array per field, one row per message, in any order."""
        stamps = np.asarray(stamp_ns, dtype=np.int64)
        order = in_stamp_order(stamps)
        return cls(
            stamp_ns=stamps[order],
            enabled=np.asarray(enabled, dtype=bool)[order],
            status=np.asarray(status, dtype=np.int64)[order],
            commanded_kpa=np.asarray(commanded_kpa, dtype=float).reshape(-1, N_CHANNELS)[order],
            measured_kpa=np.asarray(measured_kpa, dtype=float).reshape(-1, N_CHANNELS)[order],
        )


def in_stamp_order(stamps_ns: np.ndarray) -> np.ndarray | slice:
    """The index that sorts ``stamps_ns`` stably: all of it, as it is, when it is sorted.

    Messages mostly come in stamp order, and a slice indexes without copying: a bag of
    hours holds millions of them.
    """
    if (np.diff(stamps_ns) >= 0).all():
        return slice(None)
    return np.argsort(stamps_ns, kind="stable")


@dataclass(frozen=True)
class EndPose:
    """The last valid tip pose at or before a frame's end: all the pose rules look at."""

    stamp_ns: int
    #: How many valid poses carry that stamp (more than one: the stamps collapsed).
    shared: int

    @classmethod
    def last_of(cls, stamps_ns: np.ndarray, end_ns: int) -> EndPose | None:
        """The end pose among ``stamps_ns`` (valid poses' stamps, sorted), or None."""
        last = int(np.searchsorted(stamps_ns, end_ns, side="right")) - 1
        if last < 0:
            return None
        stamp = int(stamps_ns[last])
        first = int(np.searchsorted(stamps_ns, stamp, side="left"))
        return cls(stamp, last + 1 - first)


def judge(
    rules: FrameRules,
    *,
    start_ns: int,
    end_ns: int,
    period_ns: int,
    command_kpa: np.ndarray,
    states: ValveStates,
    end_pose: EndPose | None,
    check_valves: bool = True,
    check_pose: bool = True,
) -> Verdict | None:
    """Check one frame against the rules; ``None`` when it happened.

    ``end_pose``: the last valid tip pose stamped at or before ``end_ns`` (None: none).
    ``check_valves`` or ``check_pose`` false skips those rules (nothing watched them).
    """
    length = end_ns - start_ns
    if length < rules.min_frame_fraction * period_ns:
        return Verdict(
            "stamps_collapsed",
            f"frame lasted {length / _NS:.3f} s of a {period_ns / _NS:g} s period",
        )
    if check_valves:
        verdict = _judge_valves(rules, start_ns, end_ns, np.asarray(command_kpa, float), states)
        if verdict is not None:
            return verdict
    if check_pose:
        return _judge_pose(rules, start_ns, end_ns, end_pose)
    return None


def _judge_valves(
    rules: FrameRules, start_ns: int, end_ns: int, command: np.ndarray, states: ValveStates
) -> Verdict | None:
    lo = np.searchsorted(states.stamp_ns, start_ns + rules.settle_ns, side="left")
    hi = np.searchsorted(states.stamp_ns, end_ns, side="left")
    if hi <= lo:
        return Verdict(
            "valve_state_missing",
            f"no valve_state in [{(start_ns + rules.settle_ns) / _NS:.3f}, {end_ns / _NS:.3f}) s",
        )
    window = slice(lo, hi)
    stamps = states.stamp_ns[window]
    edges = np.concatenate([[start_ns + rules.settle_ns], stamps, [end_ns]])
    gaps = np.diff(edges)
    if gaps.max() > rules.max_state_gap_s * _NS:
        i = int(np.argmax(gaps))
        return Verdict(
            "valve_state_missing",
            f"no valve_state for {gaps[i] / _NS:.3f} s from {edges[i] / _NS:.3f} s "
            f"(max_state_gap_s {rules.max_state_gap_s:g})",
        )
    off = ~states.enabled[window] | (states.status[window] != 0)
    if off.any():
        i = int(np.argmax(off))
        status = int(states.status[window][i])
        return Verdict(
            "valves_not_enabled",
            f"{STATUS_NAMES.get(status, str(status))}, enabled "
            f"{bool(states.enabled[window][i])} at {stamps[i] / _NS:.3f} s",
        )
    applied = states.commanded_kpa[window]
    measured = states.measured_kpa[window]
    setpoint_error = np.abs(applied - command)
    tracking_error = np.abs(measured - applied)
    no_reading = ~np.isfinite(measured)
    bad = (
        (setpoint_error > rules.tolerance_kpa).any(axis=1)
        | (np.nan_to_num(tracking_error) > rules.tolerance_kpa).any(axis=1)
        | no_reading.any(axis=1)
    )
    if bad.any():
        i = int(np.argmax(bad))
        if no_reading[i].any():
            what = f"no pressure reading on channel {int(np.argmax(no_reading[i]))}"
        elif (setpoint_error[i] > rules.tolerance_kpa).any():
            c = int(np.argmax(setpoint_error[i]))
            what = f"applied {applied[i, c]:.1f} kPa, commanded {command[c]:.1f} on channel {c}"
        else:
            c = int(np.argmax(tracking_error[i]))
            what = f"measured {measured[i, c]:.1f} kPa, applied {applied[i, c]:.1f} on channel {c}"
        return Verdict(
            "pressure_off_command",
            f"{what} at {stamps[i] / _NS:.3f} s (tolerance {rules.tolerance_kpa:g} kPa)",
        )
    return None


def _judge_pose(
    rules: FrameRules, start_ns: int, end_ns: int, end_pose: EndPose | None
) -> Verdict | None:
    if end_pose is None or end_pose.stamp_ns <= start_ns:
        return Verdict(
            "pose_missing", f"no valid tip pose in ({start_ns / _NS:.3f}, {end_ns / _NS:.3f}] s"
        )
    stamp = end_pose.stamp_ns
    if end_pose.shared > 1:
        return Verdict(
            "stamps_collapsed",
            f"{end_pose.shared} poses share the end pose's stamp {stamp / _NS:.3f} s",
        )
    age = end_ns - stamp
    if age > rules.max_pose_age_ns:
        return Verdict(
            "pose_stale",
            f"end pose {age / _NS:.3f} s old at the frame's end (max {rules.max_pose_age_s:g} s)",
        )
    return None
