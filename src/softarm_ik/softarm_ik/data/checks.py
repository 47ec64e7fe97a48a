"""Checks of what a user hands ``softarm_dataset`` and ``softarm_train``, each one line.

- ``check_output``: an output path that is one of the inputs (or inside an input
  bag) is refused before anything is read or written;
- ``check_period``: a frame period must be a finite number of seconds above zero;
- ``check_values``: a dataset's numbers must be physically possible: finite times,
  commanded pressures within 0 to ``PRESSURE_CEILING_KPA``, measured ones within that
  plus ``MEASURED_TOLERANCE_KPA`` of sensor noise (NaN: no reading in the frame),
  and valid tip poses finite and within ``reach_limit_m`` of the base;
- ``check_frames``: a dataset with no valid frame is refused (it trains nothing).

Every failure is a ``DatasetError`` (``dataset`` re-exports it) naming the file, the
array, the first bad row and its value. No ROS, no torch.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from softarm_common.channels import PRESSURE_CEILING_KPA
from softarm_common.errors import SoftarmError

#: Sensor noise allowed beyond 0 and the ceiling in measured pressures (kPa).
MEASURED_TOLERANCE_KPA = 10.0
#: A tip farther from the base than this many times the arm's length is no arm pose.
REACH_FACTOR = 2.0
#: The arm's length when a record does not give its geometry (m).
DEFAULT_ARM_LENGTH_M = 0.5


class DatasetError(SoftarmError, ValueError):
    """A dataset, or a bag it is made from, is unusable; the message names it."""


def check_output(output: str | Path, inputs: Sequence[str | Path], what: str = "output") -> Path:
    """Return ``output`` unless it is one of ``inputs`` or inside an input directory."""
    target = Path(output).resolve()
    for raw in inputs:
        source = Path(raw).resolve()
        if target == source:
            raise DatasetError(
                f"{what} {output} is also an input: it would be overwritten; give another path"
            )
        if source.is_dir() and source in target.parents:
            raise DatasetError(
                f"{what} {output} is inside the input {raw}: write it outside the bag directory"
            )
    return Path(output)


def check_period(period_s: float | None) -> float | None:
    """Return ``period_s`` (None: measured from the bag) if it is a usable frame period."""
    if period_s is None:
        return None
    if not np.isfinite(period_s) or period_s <= 0:
        raise DatasetError(f"--period-s {period_s}: the frame period must be a time above 0 s")
    return float(period_s)


def reach_limit_m(arm: Mapping[str, Any]) -> float:
    """How far from the base a tracked tip may be: ``REACH_FACTOR`` times the arm's length.

    The length is the segments, the tool and (for a simulated arm) each segment's
    elongation at saturation, from the arm record; a record of the older single-file
    format gives two segments of ``segment_length_m``; without either,
    ``DEFAULT_ARM_LENGTH_M``.
    """
    description = arm.get("description", arm)
    mechanics = arm.get("simulator", arm)
    try:
        if "segment_lengths_m" in description:
            segments = [float(v) for v in description["segment_lengths_m"]]
        else:
            segments = [float(description["segment_length_m"])] * 2
        extension = float(mechanics.get("extension_max_m", 0.0))
        length = sum(segments) + len(segments) * extension
        length += float(description.get("tool_length_m", 0.0))
    except (KeyError, TypeError, ValueError, AttributeError):
        length = DEFAULT_ARM_LENGTH_M
    if not np.isfinite(length) or length <= 0:
        length = DEFAULT_ARM_LENGTH_M
    return REACH_FACTOR * length


def _first_bad(name: str, where: str, values: np.ndarray, bad: np.ndarray, why: str) -> None:
    if bad.any():
        row = int(np.flatnonzero(bad.reshape(len(bad), -1).any(axis=1))[0])
        count = int(bad.reshape(len(bad), -1).any(axis=1).sum())
        rows = f"{count} row{'s' if count != 1 else ''} like it"
        raise DatasetError(
            f"{where}: {name} row {row} is {np.array2string(values[row], precision=4)}: "
            f"{why} ({rows})"
        )


def check_values(dataset: Any, where: str, arm: Mapping[str, Any] | None = None) -> None:
    """Raise ``DatasetError`` unless every number of ``dataset`` is physically possible.

    ``arm`` is the arm record (default: the dataset's own) that sets the reach.
    """
    arm = dataset.arm_config if arm is None else arm
    time_s = np.asarray(dataset.time_s)
    _first_bad("time_s", where, time_s, ~np.isfinite(time_s), "not a finite time")
    commanded = np.asarray(dataset.commanded_kpa)
    _first_bad(
        "commanded_kpa",
        where,
        commanded,
        ~(np.isfinite(commanded) & (commanded >= 0) & (commanded <= PRESSURE_CEILING_KPA)),
        f"a commanded pressure must lie in 0 to {PRESSURE_CEILING_KPA:g} kPa",
    )
    measured = np.asarray(dataset.measured_kpa)
    low, high = -MEASURED_TOLERANCE_KPA, PRESSURE_CEILING_KPA + MEASURED_TOLERANCE_KPA
    _first_bad(
        "measured_kpa",
        where,
        measured,
        ~np.isnan(measured) & ~((measured >= low) & (measured <= high)),
        f"a measured pressure must lie in {low:g} to {high:g} kPa (or be NaN: no reading)",
    )
    valid = np.asarray(dataset.valid, dtype=bool)
    position = np.asarray(dataset.tip_position_m)
    orientation = np.asarray(dataset.tip_orientation_xyzw)
    finite = np.isfinite(position).all(axis=1) & np.isfinite(orientation).all(axis=1)
    _first_bad(
        "tip pose",
        where,
        np.hstack([position, orientation]),
        valid & ~finite,
        "a frame marked valid must have a finite tip pose",
    )
    limit = reach_limit_m(arm)
    safe = np.where(np.isfinite(position), position, 0.0)
    with np.errstate(over="ignore", invalid="ignore"):
        far = (np.abs(safe) > limit).any(axis=1) | (np.linalg.norm(safe, axis=1) > limit)
    _first_bad(
        "tip_position_m",
        where,
        position,
        valid & finite & far,
        f"a tip more than {limit:.2f} m from the base is out of the arm's reach "
        "(wrong units or base?)",
    )


def custom_json(custom_data: Mapping[str, str], key: str, where: str) -> dict[str, Any]:
    """The JSON object under ``key`` of a bag's ``custom_data`` ({} when absent)."""
    text = custom_data.get(key)
    if text is None:
        return {}
    try:
        value = json.loads(text)
    except ValueError as error:
        raise DatasetError(
            f"{where}: custom_data {key} is not JSON ({error}): {text[:60]!r}"
        ) from None
    if not isinstance(value, dict):
        raise DatasetError(f"{where}: custom_data {key} is {text[:60]!r}, not a JSON object")
    return value


def check_frames(dataset: Any, where: str) -> None:
    """Raise ``DatasetError`` when ``dataset`` holds no valid frame."""
    if not len(dataset) or not np.asarray(dataset.valid).any():
        raise DatasetError(
            f"{where}: {len(dataset)} frames, none valid (no tip pose within any frame): "
            "check the topics, the mocap and --period-s"
        )
