"""The training dataset: one row per 3-s frame, from bags or from the simulator.

A ``Dataset`` holds numpy arrays with one row per frame: ``time_s`` (when the
frame's command was applied), ``commanded_kpa`` and ``measured_kpa`` (N, 6),
``tip_position_m`` (N, 3) and ``tip_orientation_xyzw`` (N, 4) at the end of the
frame, ``valid`` (False where the mocap lost the tip) and ``episode`` (one per bag
or simulated run: sequence models must not run across a boundary). ``provenance``
says where the rows came from and ``arm_config`` which arm (with its
``fingerprint``), so a model trained on it can refuse another arm.

A file is one ``.npz``: the arrays plus a ``metadata`` entry holding JSON.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from softarm_common.channels import N_CHANNELS
from softarm_common.errors import SoftarmError

#: The alignment rule, recorded in every dataset's provenance.
ALIGNMENT_RULE = (
    "frame k = the k-th pressure_command (t_k = its header stamp); frame end "
    "e_k = min(t_k + period_s, t_(k+1)); measured_kpa = the last valve_state stamped in "
    "(t_k, e_k]; tip pose = the last valid tip_pose stamped in (t_k, e_k] (closest to "
    "e_k); no valid tip_pose: valid=False, pose NaN"
)

FORMAT_VERSION = 1

_ARRAYS: dict[str, tuple[tuple[int, ...], Any]] = {
    "time_s": ((), np.float64),
    "commanded_kpa": ((N_CHANNELS,), np.float64),
    "measured_kpa": ((N_CHANNELS,), np.float64),
    "tip_position_m": ((3,), np.float64),
    "tip_orientation_xyzw": ((4,), np.float64),
    "valid": ((), np.bool_),
    "episode": ((), np.int64),
}


class DatasetError(SoftarmError, ValueError):
    """A dataset, or a bag it is made from, is unusable; the message names it."""


@dataclass
class Dataset:
    """Frames of commanded and measured pressure with the tip pose at each frame's end."""

    time_s: np.ndarray
    commanded_kpa: np.ndarray
    measured_kpa: np.ndarray
    tip_position_m: np.ndarray
    tip_orientation_xyzw: np.ndarray
    valid: np.ndarray
    episode: np.ndarray
    provenance: dict[str, Any] = field(default_factory=dict)
    arm_config: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(np.asarray(self.time_s))
        for name, (shape, dtype) in _ARRAYS.items():
            array = np.ascontiguousarray(getattr(self, name), dtype=dtype)
            if array.shape != (n, *shape):
                raise DatasetError(
                    f"dataset array {name!r} has shape {array.shape}, expected {(n, *shape)}"
                )
            setattr(self, name, array)

    def __len__(self) -> int:
        return len(self.time_s)

    @property
    def fingerprint(self) -> str:
        """The arm configuration's fingerprint ("" when unknown)."""
        return str(self.arm_config.get("fingerprint", ""))

    @property
    def n_episodes(self) -> int:
        """How many distinct episodes the rows hold."""
        return len(np.unique(self.episode))

    def episodes(self) -> list[Dataset]:
        """One dataset per episode, in order of first appearance."""
        _, first = np.unique(self.episode, return_index=True)
        return [self.select(self.episode == self.episode[i]) for i in sorted(first)]

    def select(self, rows: np.ndarray | slice) -> Dataset:
        """Return the rows ``rows`` (a mask, indices or a slice) as a new dataset."""
        return Dataset(
            **{name: getattr(self, name)[rows] for name in _ARRAYS},
            provenance=dict(self.provenance),
            arm_config=dict(self.arm_config),
        )

    def save(self, path: str | Path) -> Path:
        """Write the dataset to ``path`` (``.npz`` is appended if missing); return it."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        metadata = {
            "format_version": FORMAT_VERSION,
            "provenance": self.provenance,
            "arm_config": self.arm_config,
        }
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with path.open("wb") as stream:
                np.savez(
                    stream,
                    metadata=np.array(json.dumps(metadata)),
                    **{name: getattr(self, name) for name in _ARRAYS},
                )
        except OSError as error:
            raise DatasetError(f"cannot write dataset {path}: {error.strerror}") from error
        return path

    @classmethod
    def load(cls, path: str | Path) -> Dataset:
        """Read a dataset written by ``save``."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                metadata = json.loads(str(data["metadata"]))
                arrays = {name: data[name] for name in _ARRAYS}
        except (OSError, KeyError, ValueError) as error:
            raise DatasetError(f"{path} is not a softarm dataset: {error}") from error
        if metadata.get("format_version") != FORMAT_VERSION:
            raise DatasetError(
                f"{path}: dataset format {metadata.get('format_version')!r}, "
                f"this version reads {FORMAT_VERSION}"
            )
        return cls(**arrays, provenance=metadata["provenance"], arm_config=metadata["arm_config"])

    @classmethod
    def concat(cls, datasets: Sequence[Dataset]) -> Dataset:
        """Join datasets of one arm; episodes are renumbered so none merge."""
        if not datasets:
            raise DatasetError("concat needs at least one dataset")
        prints = {d.fingerprint for d in datasets}
        if len(prints) > 1:
            raise DatasetError(
                f"cannot concat datasets of different arms (fingerprints {sorted(prints)})"
            )
        episodes = []
        offset = 0
        for dataset in datasets:
            _, relabelled = np.unique(dataset.episode, return_inverse=True)
            episodes.append(relabelled.reshape(-1) + offset)
            offset += dataset.n_episodes
        arrays = {
            name: np.concatenate([getattr(d, name) for d in datasets])
            for name in _ARRAYS
            if name != "episode"
        }
        return cls(
            **arrays,
            episode=np.concatenate(episodes),
            provenance={
                "concat": [d.provenance for d in datasets],
                "created": _now(),
                "alignment_rule": datasets[0].provenance.get("alignment_rule", ALIGNMENT_RULE),
            },
            arm_config=dict(datasets[0].arm_config),
        )

    def summary(self) -> str:
        """Return a few lines: frames, valid, episodes, pressure ranges and tip range in mm."""
        lines = [
            f"frames {len(self)}, valid {int(self.valid.sum())}, episodes {self.n_episodes}, "
            f"arm {self.fingerprint or 'unknown'}"
        ]
        if len(self):
            lines.append(
                "commanded kPa: "
                f"{np.nanmin(self.commanded_kpa):.1f} to {np.nanmax(self.commanded_kpa):.1f}"
            )
            if np.isfinite(self.measured_kpa).any():
                lines.append(
                    "measured kPa: "
                    f"{np.nanmin(self.measured_kpa):.1f} to {np.nanmax(self.measured_kpa):.1f}"
                )
            good = self.tip_position_m[self.valid]
            if len(good):
                lo, hi = good.min(axis=0) * 1000.0, good.max(axis=0) * 1000.0
                lines.append(
                    "tip mm: "
                    + ", ".join(f"{a} {lo[i]:.1f} to {hi[i]:.1f}" for i, a in enumerate("xyz"))
                )
            lines.append(f"time s: {self.time_s[0]:.1f} to {self.time_s[-1]:.1f}")
        return "\n".join(lines)


def from_simulation(
    config: Any = None,
    n_frames: int = 13_000,
    seed: int = 0,
    **kwargs: Any,
) -> Dataset:
    """Make a one-episode dataset from ``softarm_driver.collection.simulate_campaign`` (no ROS).

    ``config`` is an ``ArmConfig`` (None: the packaged default); ``kwargs`` go to
    ``simulate_campaign`` (``collection``, ``start_frame``, ``arm_seed``).
    """
    from softarm_driver.collection import simulate_campaign  # noqa: PLC0415 (only here)
    from softarm_driver.sim import ArmConfig  # noqa: PLC0415

    config = ArmConfig.default() if config is None else config
    arrays = simulate_campaign(config, n_frames, seed, **kwargs)
    return Dataset(
        time_s=arrays.time_s,
        commanded_kpa=arrays.commanded_kpa,
        measured_kpa=arrays.measured_kpa,
        tip_position_m=arrays.tip_position_m,
        tip_orientation_xyzw=arrays.tip_orientation_xyzw,
        valid=arrays.valid,
        episode=np.zeros(n_frames, dtype=np.int64),
        provenance={
            "source": "simulation",
            "collection": arrays.collection,
            "alignment_rule": "simulate_campaign: one mocap sample and one sensor reading "
            "at the end of each frame",
            "created": _now(),
        },
        arm_config=arrays.arm_config,
    )


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
