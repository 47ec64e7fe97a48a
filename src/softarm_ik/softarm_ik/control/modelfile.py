"""The model file: one ``.npz`` holding both networks, their normalization and metadata.

Written by ``softarm_train`` and read by ``softarm_ik.control.runtime`` (numpy only) and by
``softarm_ik.learn.train.load_networks`` (torch). Arrays are the networks' parameters and
buffers as float64, keyed ``forward/<name>`` and ``inverse/<name>`` exactly as torch
names them; the JSON document under the key ``meta`` holds the format version, the
normalization statistics, the network shapes, the training configuration, the arm
configuration with its fingerprint, metrics, the datasets it came from and the
campaign's mean base orientation (``base_orientation``, ``softarm_ik.control.posture``;
null when the bags held none) and the span of the training commands (``pressure_span``,
``softarm_ik.control.span``; absent from files written before it). The file needs no
pickle to load.

``read_model_file`` checks a file whole before anything uses it (``check_model``): the
meta document is a JSON object of this format with usable network shapes, a finite
normalization with positive spreads, an arm record and, if it has one, a usable span;
every array the networks need is there, of the shape those networks have, and finite.
A truncated, empty or foreign file, or one of the wrong shape, is a ``ConfigError``
naming the file and what is wrong, so a bad model never reaches a command.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from softarm_common.errors import ConfigError
from softarm_ik.control.span import PressureSpan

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

    def play_to_z(self, state_kpa: np.ndarray) -> np.ndarray:
        """Play-operator states (..., 6, R) kPa -> z-space, per channel like pressures."""
        mean, std = np.asarray(self.u_mean_kpa)[:, None], np.asarray(self.u_std_kpa)[:, None]
        return (np.asarray(state_kpa, float) - mean) / std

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
    document = json.dumps({"format": MODEL_FORMAT, **meta}, indent=1, sort_keys=True)
    tmp = path.with_name(path.name + ".partial")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tmp.open("wb") as handle:
            np.savez(
                handle, meta=np.array(document), **{k: np.asarray(v) for k, v in arrays.items()}
            )
        tmp.replace(path)
    except OSError as error:
        tmp.unlink(missing_ok=True)
        raise ConfigError(f"cannot write model file {path}: {error.strerror or error}") from None
    return path


def read_model_file(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays and meta document of a model file, or ConfigError saying what is wrong."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {key: archive[key] for key in archive.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        reason = "empty (0 bytes)" if path.is_file() and not path.stat().st_size else error
        raise ConfigError(f"cannot read model file {path}: {reason}") from None
    if not isinstance(arrays, dict) or "meta" not in arrays:
        raise ConfigError(f"{path} is not a softarm model file (no meta document)")
    try:
        meta = json.loads(str(arrays.pop("meta")))
    except ValueError as error:
        raise ConfigError(f"{path}: its meta document is not JSON ({error})") from None
    if not isinstance(meta, dict):
        raise ConfigError(f"{path}: its meta document is {type(meta).__name__}, not an object")
    if meta.get("format") != MODEL_FORMAT:
        raise ConfigError(
            f"{path} has model format {meta.get('format')!r}; this code reads {MODEL_FORMAT!r}"
        )
    check_model(arrays, meta, path)
    return arrays, meta


#: Per-step input features and outputs of F and G (``softarm_ik.learn.models``).
_NETWORKS = {"forward": (12, 3), "inverse": (6 + 3 * 3, 6)}
_NORMALIZATION = {"u_mean_kpa": 6, "u_std_kpa": 6, "p_mean_m": 3, "p_std_m": 3}


def expected_shapes(networks: Mapping[str, Any]) -> dict[str, tuple[int, ...]]:
    """The shape of every array a model with these ``networks`` shapes holds."""
    hidden, layers, fc = (int(networks[k]) for k in ("hidden", "layers", "fc"))
    operators = len(networks.get("play_radii_kpa", ()))
    shapes: dict[str, tuple[int, ...]] = {}
    for net, (features, outputs) in _NETWORKS.items():
        inputs = features + 6 * operators if net == "forward" else features
        for k in range(layers):
            shapes[f"{net}/lstm.weight_ih_l{k}"] = (4 * hidden, inputs if k == 0 else hidden)
            shapes[f"{net}/lstm.weight_hh_l{k}"] = (4 * hidden, hidden)
            shapes[f"{net}/lstm.bias_ih_l{k}"] = (4 * hidden,)
            shapes[f"{net}/lstm.bias_hh_l{k}"] = (4 * hidden,)
        shapes[f"{net}/fc.weight"] = (fc, hidden)
        shapes[f"{net}/fc.bias"] = (fc,)
        shapes[f"{net}/out.weight"] = (outputs, fc)
        shapes[f"{net}/out.bias"] = (outputs,)
    shapes.update(
        {
            "forward/du_mean": (6,),
            "forward/du_std": (6,),
            "forward/p_low": (3,),
            "forward/p_high": (3,),
            "inverse/prior.weight": (2 * layers * hidden, 3),
            "inverse/prior.bias": (2 * layers * hidden,),
            "inverse/increment_std": (3,),
            "inverse/u_low": (6,),
            "inverse/u_high": (6,),
        }
    )
    if operators:
        shapes["forward/play_radii_z"] = (6, operators)
    return shapes


def _whole(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 1


def check_model(arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any], path: Path) -> None:
    """Raise ``ConfigError`` naming ``path`` unless the model is whole and usable."""
    networks = meta.get("networks")
    if not isinstance(networks, dict):
        raise ConfigError(f"{path}: its meta document has no 'networks' shapes")
    for key in ("window", "hidden", "layers", "fc"):
        if not _whole(networks.get(key)):
            raise ConfigError(
                f"{path}: networks.{key} is {networks.get(key)!r}, not a whole number >= 1"
            )
    if networks["window"] < 2:
        raise ConfigError(f"{path}: networks.window is {networks['window']}, it must be >= 2")
    radii = networks.get("play_radii_kpa", [])
    if not isinstance(radii, list) or not all(
        isinstance(r, int | float) and math.isfinite(r) and r > 0 for r in radii
    ):
        raise ConfigError(
            f"{path}: networks.play_radii_kpa is {radii!r}, not a list of radii > 0 kPa"
        )
    if networks.get("forward_output") not in ("sigmoid", "linear"):
        raise ConfigError(
            f"{path}: networks.forward_output is {networks.get('forward_output')!r}, "
            "not 'sigmoid' or 'linear'"
        )
    norm = meta.get("normalization")
    if not isinstance(norm, dict) or set(norm) != set(_NORMALIZATION):
        raise ConfigError(f"{path}: its normalization must have {sorted(_NORMALIZATION)}")
    for key, size in _NORMALIZATION.items():
        values = norm[key]
        if (
            not isinstance(values, list)
            or len(values) != size
            or not all(isinstance(v, int | float) and math.isfinite(v) for v in values)
        ):
            raise ConfigError(f"{path}: normalization.{key} must be {size} finite numbers")
        if "_std_" in key and not all(v > 0 for v in values):
            raise ConfigError(f"{path}: normalization.{key} must be above 0: {values}")
    arm = meta.get("arm_config")
    if not isinstance(arm, dict) or not isinstance(meta.get("fingerprint"), str):
        raise ConfigError(f"{path}: its meta document has no arm_config and fingerprint")
    description = arm.get("description", arm)
    ceiling = description.get("max_pressure_kpa") if isinstance(description, dict) else None
    if not isinstance(ceiling, int | float) or not 0 < ceiling <= 250.0:
        raise ConfigError(f"{path}: the arm's max_pressure_kpa is {ceiling!r}, not in (0, 250]")
    if meta.get("pressure_span") is not None:
        try:
            PressureSpan.from_dict(meta["pressure_span"])
        except ConfigError as error:
            raise ConfigError(f"{path}: {error}") from None
    for key, shape in expected_shapes(networks).items():
        if key not in arrays:
            raise ConfigError(f"{path}: model file lacks the array {key}")
        array = arrays[key]
        if array.shape != shape:
            raise ConfigError(
                f"{path}: array {key} has shape {array.shape}, the networks in its meta "
                f"document need {shape}"
            )
        if not np.issubdtype(array.dtype, np.number) or not np.isfinite(array).all():
            raise ConfigError(f"{path}: array {key} holds values that are not finite numbers")


def normalization_from_meta(meta: Mapping[str, Any]) -> Normalization:
    """The Normalization recorded in a meta document."""
    return Normalization(**{k: tuple(v) for k, v in meta["normalization"].items()})


def normalization_to_meta(norm: Normalization) -> dict[str, list[float]]:
    """JSON-ready form of a Normalization."""
    return {k: list(v) for k, v in asdict(norm).items()}
