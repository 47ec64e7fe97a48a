"""The simulated arm's parameters: one dataclass, loaded from a documented YAML file.

``config/arm.yaml`` in this package is the default and documents every parameter
(unit and meaning). ``ArmConfig.fingerprint()`` hashes the parameters that define
the arm's geometry and mechanics, so a model trained on one arm can refuse another.

Bags, datasets and models carry an arm as its *record*, ``ArmConfig.record()``:
every parameter plus ``fingerprint``. ``ArmConfig.from_record`` reads one back and
``check_same_arm`` is the one test that two records describe one arm (it names the
parameters that differ when they do not).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from ament_index_python.packages import get_package_share_directory

from softarm_common.channels import PRESSURE_CEILING_KPA
from softarm_common.errors import ConfigError, SoftarmError

#: Parameters that do not change the arm itself (sensors, where the mocap sees it,
#: numerics): they are left out of the fingerprint.
_NOT_MECHANICAL = frozenset(
    {
        "pressure_noise_kpa",
        "mocap_noise_m",
        "mocap_orientation_noise_rad",
        "mocap_dropout_probability",
        "base_in_world_position_m",
        "base_in_world_orientation_xyzw",
        "substep_s",
    }
)


def _number(value: Any) -> Any:
    """Integers become floats; anything else is left for validation to judge."""
    if isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def default_config_path() -> Path:
    """Where the packaged ``arm.yaml`` is: the source tree, else the installed share."""
    source = Path(__file__).resolve().parents[2] / "config" / "arm.yaml"
    if source.exists():
        return source
    return Path(get_package_share_directory("softarm_common")) / "config" / "arm.yaml"


@dataclasses.dataclass(frozen=True)
class ArmConfig:
    """Geometry, actuator mechanics, sensors and numerics of one simulated arm.

    Units are in the names; ``config/arm.yaml`` explains each field.
    """

    segment_length_m: float = 0.15
    actuator_offset_m: float = 0.02
    actuator_angles_deg: tuple[float, float, float] = (0.0, 120.0, 240.0)
    segment2_twist_deg: float = 0.0
    max_pressure_kpa: float = 250.0
    valve_tau_inflate_s: float = 0.15
    valve_tau_deflate_s: float = 0.25
    extension_max_m: float = 0.02
    saturation_kpa: float = 150.0
    hysteresis_play_kpa: tuple[float, ...] = (20.0, 40.0, 80.0)
    hysteresis_weights: tuple[float, ...] = (0.3, 0.4, 0.3)
    creep_fraction: float = 0.35
    creep_time_constant_s: float = 3.0
    gain_variation: float = 0.03
    gravity_direction: tuple[float, float, float] = (0.0, -1.0, 0.0)
    sag_compliance_per_m2: float = 1.2
    sag_stiffening_kpa: float = 150.0
    pressure_noise_kpa: float = 0.5
    mocap_noise_m: float = 0.0003
    mocap_orientation_noise_rad: float = 0.002
    mocap_dropout_probability: float = 0.01
    base_in_world_position_m: tuple[float, float, float] = (0.4, 0.0, 1.0)
    base_in_world_orientation_xyzw: tuple[float, float, float, float] = (0.5, 0.5, 0.5, 0.5)
    substep_s: float = 0.05

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, (list, tuple)):
                object.__setattr__(self, field.name, tuple(_number(v) for v in value))
            else:
                object.__setattr__(self, field.name, _number(value))
        self._validate()

    def _validate(self) -> None:
        def fail(name: str, why: str) -> None:
            raise ConfigError(f"arm config {name} = {getattr(self, name)!r}: {why}")

        for field in dataclasses.fields(self):
            values = getattr(self, field.name)
            flat = values if isinstance(values, tuple) else (values,)
            if not all(isinstance(v, float) and math.isfinite(v) for v in flat):
                fail(field.name, "must be finite numbers")
        for name in (
            "segment_length_m",
            "actuator_offset_m",
            "valve_tau_inflate_s",
            "valve_tau_deflate_s",
            "extension_max_m",
            "saturation_kpa",
            "creep_time_constant_s",
            "sag_stiffening_kpa",
            "substep_s",
        ):
            if getattr(self, name) <= 0:
                fail(name, "must be positive")
        for name in (
            "gain_variation",
            "sag_compliance_per_m2",
            "pressure_noise_kpa",
            "mocap_noise_m",
            "mocap_orientation_noise_rad",
        ):
            if getattr(self, name) < 0:
                fail(name, "must not be negative")
        if not 0 < self.max_pressure_kpa <= PRESSURE_CEILING_KPA:
            fail("max_pressure_kpa", f"must lie in (0, {PRESSURE_CEILING_KPA}]")
        if not 0 <= self.creep_fraction < 1:
            fail("creep_fraction", "must lie in [0, 1)")
        if not 0 <= self.mocap_dropout_probability < 1:
            fail("mocap_dropout_probability", "must lie in [0, 1)")
        if len(self.actuator_angles_deg) != 3:
            fail("actuator_angles_deg", "needs three angles (actuators a, b, c)")
        if len(self.hysteresis_play_kpa) != len(self.hysteresis_weights):
            fail("hysteresis_weights", "needs one weight per hysteresis_play_kpa entry")
        if not self.hysteresis_play_kpa or min(self.hysteresis_play_kpa) < 0:
            fail("hysteresis_play_kpa", "needs at least one non-negative width")
        if min(self.hysteresis_weights) < 0 or not math.isclose(
            sum(self.hysteresis_weights), 1.0, abs_tol=1e-6
        ):
            fail("hysteresis_weights", "must be non-negative and sum to 1")
        if len(self.gravity_direction) != 3 or math.hypot(*self.gravity_direction) == 0:
            fail("gravity_direction", "needs a non-zero 3-vector")
        if len(self.base_in_world_position_m) != 3:
            fail("base_in_world_position_m", "needs three coordinates")
        quaternion = self.base_in_world_orientation_xyzw
        if len(quaternion) != 4 or not math.isclose(math.hypot(*quaternion), 1.0, abs_tol=1e-6):
            fail("base_in_world_orientation_xyzw", "needs a unit quaternion x, y, z, w")

    @classmethod
    def load(cls, path: str | Path | None = None) -> ArmConfig:
        """Read a YAML file (``None``: the packaged default); missing keys take defaults."""
        source = default_config_path() if path is None or str(path) == "" else Path(path)
        try:
            data = yaml.safe_load(source.read_text()) or {}
        except OSError as error:
            raise ConfigError(f"arm config {source}: cannot read: {error}") from None
        except yaml.YAMLError as error:
            raise ConfigError(f"arm config {source}: not valid YAML: {error}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"arm config {source}: expected a mapping of parameters")
        return cls.from_dict(data, where=str(source))

    @classmethod
    def default(cls) -> ArmConfig:
        """The packaged default configuration (``config/arm.yaml``)."""
        return cls.load(None)

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "dict") -> ArmConfig:
        """Build from a mapping such as ``to_dict()`` gives; ``fingerprint`` is ignored."""
        names = {field.name for field in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names - {"fingerprint"})
        if unknown:
            raise ConfigError(f"arm config {where}: unknown parameters {unknown}")
        try:
            return cls(**{k: v for k, v in data.items() if k in names})
        except TypeError as error:
            raise ConfigError(f"arm config {where}: {error}") from None

    def to_dict(self) -> dict[str, Any]:
        """Every parameter as plain YAML/JSON types (tuples become lists)."""
        return {
            field.name: list(value) if isinstance(value, tuple) else value
            for field in dataclasses.fields(self)
            for value in [getattr(self, field.name)]
        }

    def fingerprint(self) -> str:
        """A stable 12-hex-digit hash of the geometry and mechanics (not noise, not numerics)."""
        mechanical = {k: v for k, v in self.to_dict().items() if k not in _NOT_MECHANICAL}
        text = json.dumps(mechanical, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def record(self) -> dict[str, Any]:
        """The arm as bags, datasets and models record it: ``to_dict()`` plus ``fingerprint``."""
        return {**self.to_dict(), "fingerprint": self.fingerprint()}

    @classmethod
    def from_record(cls, record: Mapping[str, Any], where: str = "record") -> ArmConfig:
        """Rebuild an arm from its ``record()``; ConfigError if the fingerprint disagrees."""
        config = cls.from_dict(dict(record), where=where)
        recorded = record.get("fingerprint")
        if recorded is not None and recorded != config.fingerprint():
            raise ConfigError(
                f"arm config {where}: fingerprint {recorded} does not match its parameters "
                f"({config.fingerprint()})"
            )
        return config

    def replace(self, **changes: Any) -> ArmConfig:
        """A copy with some parameters changed (validated again)."""
        return dataclasses.replace(self, **changes)


def arm_differences(expected: Mapping[str, Any], actual: Mapping[str, Any]) -> list[str]:
    """The mechanical parameters two arm records both give and disagree on, as text."""
    return [
        f"{name} {expected[name]!r} vs {actual[name]!r}"
        for name in sorted(set(expected) & set(actual) - _NOT_MECHANICAL - {"fingerprint"})
        if expected[name] != actual[name]
    ]


def check_same_arm(
    expected: Mapping[str, Any],
    actual: Mapping[str, Any],
    message: str,
    hint: str = "",
    error: type[SoftarmError] = ConfigError,
) -> None:
    """Raise ``error`` unless two arm records (``ArmConfig.record()``) are one arm.

    They are one arm when their fingerprints agree (a record without one is an
    unknown arm, ``""``). ``message`` may name ``{expected}`` and ``{actual}``, the
    two fingerprints; the parameters that differ follow it, then ``hint``.
    """
    want = str(expected.get("fingerprint", ""))
    got = str(actual.get("fingerprint", ""))
    if want == got:
        return
    text = message.format(expected=want or "unknown", actual=got or "unknown")
    differences = arm_differences(expected, actual)
    if differences:
        text += f" (differ in {', '.join(differences)})"
    raise error(f"{text}: {hint}" if hint else text)
