"""A simulated arm's configuration: an arm description plus the simulator's mechanics.

``config/sim_arm.yaml`` in this package is the packaged simulator file and documents
every mechanics field (unit and meaning). A simulator file names the arm description
it simulates under ``arm:`` (a path relative to the simulator file; ``""``: the
packaged ``softarm_common/config/arm.yaml``) and gives the mechanics nobody can
measure on a real arm: valve lags, hysteresis, saturation, creep, gain variation,
gravity sag, sensor noise, where the mocap sees the base, the integration substep.

A ``SimulatedArm`` is a ``SimulatorConfig`` plus a seed; its identity, the record
``SimulatorConfig.record(seed)``, is all three (``softarm_common.arm.arm_record``).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from softarm_common.arm import (
    CONVERT_HINT,
    ArmDescription,
    arm_record,
    description_of,
    is_legacy,
    read_yaml_mapping,
    share_config_path,
    upgrade_record,
)
from softarm_common.errors import ConfigError

_DESCRIPTION_FIELDS = frozenset(field.name for field in dataclasses.fields(ArmDescription))


def default_simulator_path() -> Path:
    """Where the packaged simulator file ``sim_arm.yaml`` is."""
    return share_config_path("softarm_sim", "sim_arm.yaml")


def _number(value: Any) -> Any:
    if isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


@dataclasses.dataclass(frozen=True)
class SimulatorConfig:
    """The arm a simulation plays (``arm``) and the simulator's mechanics.

    Units are in the names; ``config/sim_arm.yaml`` explains each field. The arm's
    own fields (``max_pressure_kpa``, ``gravity_direction``, ...) are ``arm``'s.
    """

    arm: ArmDescription = dataclasses.field(default_factory=ArmDescription)
    valve_tau_inflate_s: float = 0.15
    valve_tau_deflate_s: float = 0.25
    extension_max_m: float = 0.02
    saturation_kpa: float = 150.0
    hysteresis_play_kpa: tuple[float, ...] = (20.0, 40.0, 80.0)
    hysteresis_weights: tuple[float, ...] = (0.3, 0.4, 0.3)
    creep_fraction: float = 0.35
    creep_time_constant_s: float = 3.0
    gain_variation: float = 0.03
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
        if not isinstance(self.arm, ArmDescription):
            raise ConfigError(f"simulator arm must be an ArmDescription, got {self.arm!r}")
        for name in self.mechanics_names():
            value = getattr(self, name)
            if isinstance(value, (list, tuple)):
                object.__setattr__(self, name, tuple(_number(v) for v in value))
            else:
                object.__setattr__(self, name, _number(value))
        self._validate()

    @classmethod
    def mechanics_names(cls) -> list[str]:
        """The simulator's own fields, in file order (everything but ``arm``)."""
        return [field.name for field in dataclasses.fields(cls) if field.name != "arm"]

    def _validate(self) -> None:
        def fail(name: str, why: str) -> None:
            raise ConfigError(f"simulator {name} = {getattr(self, name)!r}: {why}")

        for name in self.mechanics_names():
            values = getattr(self, name)
            flat = values if isinstance(values, tuple) else (values,)
            if not all(isinstance(v, float) and math.isfinite(v) for v in flat):
                fail(name, "must be finite numbers")
        for name in (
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
        if not 0 <= self.creep_fraction < 1:
            fail("creep_fraction", "must lie in [0, 1)")
        if not 0 <= self.mocap_dropout_probability < 1:
            fail("mocap_dropout_probability", "must lie in [0, 1)")
        if len(self.hysteresis_play_kpa) != len(self.hysteresis_weights):
            fail("hysteresis_weights", "needs one weight per hysteresis_play_kpa entry")
        if not self.hysteresis_play_kpa or min(self.hysteresis_play_kpa) < 0:
            fail("hysteresis_play_kpa", "needs at least one non-negative width")
        if min(self.hysteresis_weights) < 0 or not math.isclose(
            sum(self.hysteresis_weights), 1.0, abs_tol=1e-6
        ):
            fail("hysteresis_weights", "must be non-negative and sum to 1")
        if len(self.base_in_world_position_m) != 3:
            fail("base_in_world_position_m", "needs three coordinates")
        quaternion = self.base_in_world_orientation_xyzw
        if len(quaternion) != 4 or not math.isclose(math.hypot(*quaternion), 1.0, abs_tol=1e-6):
            fail("base_in_world_orientation_xyzw", "needs a unit quaternion x, y, z, w")

    # -- the arm's fields, for the simulator's code -----------------------------------------
    @property
    def max_pressure_kpa(self) -> float:
        """The arm's pressure limit, kPa."""
        return self.arm.max_pressure_kpa

    # -- files ------------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path | None = None) -> SimulatorConfig:
        """Read a simulator file (``None`` or ``""``: the packaged ``sim_arm.yaml``).

        An arm description file is simulated with the packaged mechanics.
        """
        source = default_simulator_path() if path is None or str(path) == "" else Path(path)
        data = read_yaml_mapping(source, "simulator file")
        if is_legacy(data):
            raise ConfigError(
                f"simulator file {source}: this is the old single-file arm configuration "
                f"(one segment_length_m for both segments); {CONVERT_HINT.format(path=source)}"
            )
        if "arm" not in data and set(data) & _DESCRIPTION_FIELDS:
            return cls.load(None).replace(arm=ArmDescription.load(source))
        arm = data.pop("arm", None)
        if arm is None:
            raise ConfigError(
                f"simulator file {source}: needs 'arm:', the arm description it simulates "
                "('' for the packaged one)"
            )
        if not isinstance(arm, str):
            raise ConfigError(f"simulator file {source}: 'arm' must be a file path, got {arm!r}")
        description = ArmDescription.load(source.parent / arm if arm else None)
        return cls.from_dict(data, description, where=str(source))

    @classmethod
    def default(cls) -> SimulatorConfig:
        """The packaged simulated arm (``config/sim_arm.yaml``)."""
        return cls.load(None)

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], arm: ArmDescription, where: str = "dict"
    ) -> SimulatorConfig:
        """Build from mechanics fields (missing ones take the defaults) and an arm."""
        names = set(cls.mechanics_names())
        unknown = sorted(set(data) - names)
        if unknown:
            misplaced = sorted(set(unknown) & _DESCRIPTION_FIELDS)
            hint = f" ({misplaced} belong in the arm description)" if misplaced else ""
            raise ConfigError(f"simulator file {where}: unknown fields {unknown}{hint}")
        try:
            return cls(arm=arm, **data)
        except TypeError as error:
            raise ConfigError(f"simulator file {where}: {error}") from None

    def mechanics(self) -> dict[str, Any]:
        """The simulator's fields as plain YAML/JSON types."""
        return {
            name: list(value) if isinstance(value, tuple) else value
            for name in self.mechanics_names()
            for value in [getattr(self, name)]
        }

    # -- identity ---------------------------------------------------------------------------
    def record(self, seed: int | None) -> dict[str, Any]:
        """The record of the simulated arm this configuration and ``seed`` make."""
        return arm_record(self.arm, self.mechanics(), None if seed is None else int(seed))

    def fingerprint(self, seed: int | None) -> str:
        """The simulated arm's fingerprint: description, mechanics (not noise) and seed."""
        return str(self.record(seed)["fingerprint"])

    @classmethod
    def from_record(cls, record: dict[str, Any], where: str = "record") -> SimulatorConfig:
        """The configuration of a simulated arm's record (a real arm's: ConfigError)."""
        record = upgrade_record(record)
        description = description_of(record, where)
        if "simulator" not in record:
            raise ConfigError(
                f"arm record {where}: a real arm ('{description.name}'), not a simulated one"
            )
        return cls.from_dict(dict(record["simulator"]), description, where=where)

    def replace(self, **changes: Any) -> SimulatorConfig:
        """A copy with some fields changed, the arm description's fields too."""
        arm_changes = {k: changes.pop(k) for k in list(changes) if k in _DESCRIPTION_FIELDS}
        arm = changes.pop("arm", self.arm)
        if arm_changes:
            arm = arm.replace(**arm_changes)
        return dataclasses.replace(self, arm=arm, **changes)
