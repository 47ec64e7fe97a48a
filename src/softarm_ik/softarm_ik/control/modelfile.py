"""The model file: one ``.npz`` holding both networks, their normalization and metadata.

Written by ``softarm_train`` and read by ``softarm_ik.control.runtime`` (numpy only) and by
``softarm_ik.learn.train.load_networks`` (torch). Arrays are the networks' parameters and
buffers as float64, keyed ``forward/<name>`` and ``inverse/<name>`` exactly as torch
names them; the JSON document under the key ``meta`` holds the format version, the
normalization statistics, the network shapes, the training configuration, the arm
configuration with its fingerprint, metrics and the datasets it came from. The file
needs no pickle to load.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from softarm_common.errors import ConfigError

#: Bumped whenever the arrays or the meta document change meaning.
MODEL_FORMAT = "softarm-dual-lstm/1"


@dataclass(frozen=True)
class Normalization:
    """z-score statistics of the training frames, in physical units (kPa, metres)."""

    u_mean_kpa: tuple[float, ...]
    u_std_kpa: tuple[float, ...]
    p_mean_m: tuple[float, float, float]
    p_std_m: tuple[float, float, float]

    @classmethod
    def fit(cls, u_kpa: np.ndarray, p_m: np.ndarray) -> Normalization:
        """Statistics of pressures (N, 6) and positions (N, 3); constant columns get std 1."""
        u_std = np.where(u_kpa.std(0) > 1e-9, u_kpa.std(0), 1.0)
        p_std = np.where(p_m.std(0) > 1e-12, p_m.std(0), 1.0)
        return cls(
            tuple(map(float, u_kpa.mean(0))),
            tuple(map(float, u_std)),
            tuple(map(float, p_m.mean(0))),
            tuple(map(float, p_std)),
        )

    def u_to_z(self, u_kpa: np.ndarray) -> np.ndarray:
        """Pressures kPa -> z-space."""
        return (np.asarray(u_kpa, float) - self.u_mean_kpa) / self.u_std_kpa

    def u_from_z(self, u_z: np.ndarray) -> np.ndarray:
        """z-space -> pressures kPa."""
        return np.asarray(u_z, float) * self.u_std_kpa + self.u_mean_kpa

    def p_to_z(self, p_m: np.ndarray) -> np.ndarray:
        """Positions m -> z-space."""
        return (np.asarray(p_m, float) - self.p_mean_m) / self.p_std_m

    def p_from_z(self, p_z: np.ndarray) -> np.ndarray:
        """z-space -> positions m."""
        return np.asarray(p_z, float) * self.p_std_m + self.p_mean_m


def write_model_file(
    path: str | Path, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]
) -> Path:
    """Write arrays and the meta document (JSON) to one ``.npz``; return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    document = json.dumps({"format": MODEL_FORMAT, **meta}, indent=1, sort_keys=True)
    tmp = path.with_name(path.name + ".partial")
    with tmp.open("wb") as handle:
        np.savez(handle, meta=np.array(document), **{k: np.asarray(v) for k, v in arrays.items()})
    tmp.replace(path)
    return path


def read_model_file(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays and meta document of a model file, or ConfigError saying what is wrong."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {key: archive[key] for key in archive.files}
    except (OSError, ValueError) as error:
        raise ConfigError(f"cannot read model file {path}: {error}") from error
    if "meta" not in arrays:
        raise ConfigError(f"{path} is not a softarm model file (no meta document)")
    meta = json.loads(str(arrays.pop("meta")))
    if meta.get("format") != MODEL_FORMAT:
        raise ConfigError(
            f"{path} has model format {meta.get('format')!r}; this code reads {MODEL_FORMAT!r}"
        )
    return arrays, meta


def normalization_from_meta(meta: Mapping[str, Any]) -> Normalization:
    """The Normalization recorded in a meta document."""
    return Normalization(**{k: tuple(v) for k, v in meta["normalization"].items()})


def normalization_to_meta(norm: Normalization) -> dict[str, list[float]]:
    """JSON-ready form of a Normalization."""
    return {k: list(v) for k, v in asdict(norm).items()}
