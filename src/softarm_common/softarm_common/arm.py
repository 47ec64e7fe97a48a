"""The arm description: what a real arm is, in one documented YAML file, and its record.

``ArmDescription`` is one physical arm as a person can measure it: a name or serial,
both segments' lengths, each segment's actuator angles and offsets, the tool's length,
which valve-board channel each actuator is plumbed to, the pressure limit, and how it
is mounted (gravity in ``softarm_base``). ``config/arm.yaml`` in this package is the
packaged arm and documents every field (unit and meaning). Its ``fingerprint()``
hashes exactly these fields.

A simulated arm (``softarm_sim.config``) is a description plus simulator mechanics
plus a seed; its identity is all three.

Bags, datasets and models carry an arm as its *record* (``arm_record``)::

    {"name": ..., "description": {...}, "fingerprint": ...}           # a real arm
    {..., "simulator": {...}, "seed": 0}                               # a simulated arm

``check_same_arm`` is the one test that two records describe one arm: their
descriptions agree and, when both are simulated, so do their mechanics (the seed is
which instance, and is reported, not compared). It names the two arms and the fields
that differ. ``load_arm`` reads what a node's ``arm`` parameter names. Records of the
single-file format before descriptions existed are read through ``upgrade_record``.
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

from softarm_common.channels import CHANNEL_NAMES, N_CHANNELS, PRESSURE_CEILING_KPA
from softarm_common.errors import ConfigError, SoftarmError
from softarm_common.yamlfile import load_yaml

#: Simulator fields that do not change the simulated arm itself (sensor noise, where
#: the mocap sees it, numerics): left out of its fingerprint and of arm comparisons.
SIMULATOR_NOT_MECHANICAL = frozenset(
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

#: The single-file arm configuration before descriptions existed: its fields and defaults.
LEGACY_DEFAULTS: dict[str, Any] = {
    "segment_length_m": 0.15,
    "actuator_offset_m": 0.02,
    "actuator_angles_deg": [0.0, 120.0, 240.0],
    "segment2_twist_deg": 0.0,
    "max_pressure_kpa": 250.0,
    "valve_tau_inflate_s": 0.15,
    "valve_tau_deflate_s": 0.25,
    "extension_max_m": 0.02,
    "saturation_kpa": 150.0,
    "hysteresis_play_kpa": [20.0, 40.0, 80.0],
    "hysteresis_weights": [0.3, 0.4, 0.3],
    "creep_fraction": 0.35,
    "creep_time_constant_s": 3.0,
    "gain_variation": 0.03,
    "gravity_direction": [0.0, -1.0, 0.0],
    "sag_compliance_per_m2": 1.2,
    "sag_stiffening_kpa": 150.0,
    "pressure_noise_kpa": 0.5,
    "mocap_noise_m": 0.0003,
    "mocap_orientation_noise_rad": 0.002,
    "mocap_dropout_probability": 0.01,
    "base_in_world_position_m": [0.4, 0.0, 1.0],
    "base_in_world_orientation_xyzw": [0.5, 0.5, 0.5, 0.5],
    "substep_s": 0.05,
}
#: Legacy fields that became description fields.
_LEGACY_GEOMETRY = frozenset(
    {
        "segment_length_m",
        "actuator_offset_m",
        "actuator_angles_deg",
        "segment2_twist_deg",
        "max_pressure_kpa",
        "gravity_direction",
    }
)
#: What a converted legacy file or record is called.
LEGACY_NAME = "converted"

CONVERT_HINT = (
    "convert it once with `softarm_arm convert {path} --name NAME` (writes an arm "
    "description and a simulator file)"
)


def _number(value: Any) -> Any:
    """Integers become floats; anything else is left for validation to judge."""
    if isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _floats(value: Any) -> Any:
    """Nested lists and tuples as tuples of floats (integers become floats)."""
    if isinstance(value, (list, tuple)):
        return tuple(_floats(v) for v in value)
    return _number(value)


def _plain(value: Any) -> Any:
    """Tuples as lists, recursively (YAML and JSON types)."""
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def _hash(data: Any) -> str:
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def share_config_path(package: str, name: str) -> Path:
    """A packaged config file: the source tree's, else the installed share's."""
    source = Path(__file__).resolve().parents[2] / package / "config" / name
    if source.exists():
        return source
    return Path(get_package_share_directory(package)) / "config" / name


def default_config_path() -> Path:
    """Where the packaged arm description ``arm.yaml`` is."""
    return share_config_path("softarm_common", "arm.yaml")


def read_yaml_mapping(path: str | Path, what: str) -> dict[str, Any]:
    """A YAML file's top-level mapping; ConfigError naming the file otherwise."""
    source = Path(path)
    try:
        data = load_yaml(source.read_text())
    except OSError as error:
        raise ConfigError(f"{what} {source}: cannot read: {error}") from None
    except yaml.YAMLError as error:
        raise ConfigError(f"{what} {source}: not valid YAML: {error}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {source}: expected a mapping of fields")
    return data


def is_legacy(data: Mapping[str, Any]) -> bool:
    """True for the single-file arm configuration of before (one ``segment_length_m``)."""
    return "segment_length_m" in data or "segment2_twist_deg" in data


def split_legacy(data: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """A legacy single-file configuration as (description fields, simulator fields).

    Missing fields take the legacy defaults; segment 2's actuator angles are segment 1's
    turned by ``segment2_twist_deg``. ConfigError names an unknown field.
    """
    unknown = sorted(set(data) - set(LEGACY_DEFAULTS) - {"fingerprint"})
    if unknown:
        raise ConfigError(f"legacy arm configuration: unknown parameters {unknown}")
    full = {**LEGACY_DEFAULTS, **{k: v for k, v in data.items() if k != "fingerprint"}}
    length, offset = full["segment_length_m"], full["actuator_offset_m"]
    angles = [_number(a) for a in full["actuator_angles_deg"]]
    twist = _number(full["segment2_twist_deg"])
    description = {
        "name": LEGACY_NAME,
        "segment_lengths_m": [length, length],
        "actuator_offsets_m": [offset, offset],
        "actuator_angles_deg": [angles, [a + twist for a in angles]],
        "tool_length_m": 0.0,
        "board_channels": {name: i for i, name in enumerate(CHANNEL_NAMES)},
        "max_pressure_kpa": full["max_pressure_kpa"],
        "gravity_direction": full["gravity_direction"],
    }
    simulator = {k: v for k, v in full.items() if k not in _LEGACY_GEOMETRY}
    return description, simulator


@dataclasses.dataclass(frozen=True)
class ArmDescription:
    """One physical arm as measured: geometry, wiring, limit and mount.

    Units are in the names; ``config/arm.yaml`` explains each field. Per-segment
    tuples are (segment 1 at the forearm, segment 2). ``board_channels`` holds, in
    channel order ``CHANNEL_NAMES``, the valve-board channel each actuator is on.
    """

    name: str = "softarm-default"
    segment_lengths_m: tuple[float, float] = (0.15, 0.15)
    actuator_offsets_m: tuple[float, float] = (0.02, 0.02)
    actuator_angles_deg: tuple[tuple[float, ...], ...] = ((0.0, 120.0, 240.0), (0.0, 120.0, 240.0))
    tool_length_m: float = 0.0
    board_channels: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    max_pressure_kpa: float = 250.0
    gravity_direction: tuple[float, float, float] = (0.0, -1.0, 0.0)

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            if field.name in ("name", "board_channels"):
                continue
            object.__setattr__(self, field.name, _floats(getattr(self, field.name)))
        channels = self.board_channels
        if isinstance(channels, Mapping):
            names = list(channels)
            if sorted(names) != sorted(CHANNEL_NAMES):
                self._fail("board_channels", f"needs exactly the channels {list(CHANNEL_NAMES)}")
            channels = tuple(channels[name] for name in CHANNEL_NAMES)
        object.__setattr__(self, "board_channels", tuple(channels))
        self._validate()

    def _fail(self, name: str, why: str) -> None:
        raise ConfigError(f"arm description {name} = {getattr(self, name)!r}: {why}")

    def _validate(self) -> None:
        fail = self._fail
        if not isinstance(self.name, str) or not self.name.strip():
            fail("name", "needs a name or serial number")
        for name in (
            "segment_lengths_m",
            "actuator_offsets_m",
            "actuator_angles_deg",
            "tool_length_m",
            "max_pressure_kpa",
            "gravity_direction",
        ):
            flat = _flatten(getattr(self, name))
            if not all(isinstance(v, float) and math.isfinite(v) for v in flat):
                fail(name, "must be finite numbers")
        for name in ("segment_lengths_m", "actuator_offsets_m"):
            values = getattr(self, name)
            if len(values) != 2 or min(values) <= 0:
                fail(name, "needs two positive values (segment 1, segment 2)")
        angles = self.actuator_angles_deg
        if len(angles) != 2 or any(not isinstance(a, tuple) or len(a) != 3 for a in angles):
            fail("actuator_angles_deg", "needs two lists of three angles (actuators a, b, c)")
        if self.tool_length_m < 0:
            fail("tool_length_m", "must not be negative")
        board = self.board_channels
        if (
            len(board) != N_CHANNELS
            or any(not isinstance(c, int) or isinstance(c, bool) for c in board)
            or sorted(board) != list(range(N_CHANNELS))
        ):
            fail("board_channels", f"needs each of the board channels 0..{N_CHANNELS - 1} once")
        if not 0 < self.max_pressure_kpa <= PRESSURE_CEILING_KPA:
            fail("max_pressure_kpa", f"must lie in (0, {PRESSURE_CEILING_KPA}]")
        if len(self.gravity_direction) != 3 or math.hypot(*self.gravity_direction) == 0:
            fail("gravity_direction", "needs a non-zero 3-vector")

    # -- files and dicts ------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path | None = None) -> ArmDescription:
        """Read a description YAML file (``None`` or ``""``: the packaged ``arm.yaml``)."""
        source = default_config_path() if path is None or str(path) == "" else Path(path)
        data = read_yaml_mapping(source, "arm description")
        if is_legacy(data):
            raise ConfigError(
                f"arm description {source}: this is the old single-file arm configuration "
                f"(one segment_length_m for both segments); {CONVERT_HINT.format(path=source)}"
            )
        if "arm" in data:
            raise ConfigError(
                f"arm description {source}: this is a simulator file (it names an arm "
                "description under 'arm:'); give the description itself, or run the "
                "simulator (fake_hardware) on it"
            )
        return cls.from_dict(data, where=str(source))

    @classmethod
    def default(cls) -> ArmDescription:
        """The packaged arm (``config/arm.yaml``)."""
        return cls.load(None)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "dict") -> ArmDescription:
        """Build from a mapping such as ``to_dict()`` gives; every field is required."""
        names = [field.name for field in dataclasses.fields(cls)]
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ConfigError(f"arm description {where}: unknown fields {unknown}")
        missing = [name for name in names if name not in data]
        if missing:
            raise ConfigError(f"arm description {where}: missing fields {missing}")
        try:
            return cls(**dict(data))
        except ConfigError as error:
            raise ConfigError(f"{where}: {error}") from None
        except TypeError as error:
            raise ConfigError(f"arm description {where}: {error}") from None

    def to_dict(self) -> dict[str, Any]:
        """Every field as plain YAML/JSON types (``board_channels`` by channel name)."""
        out = {field.name: _plain(getattr(self, field.name)) for field in dataclasses.fields(self)}
        out["board_channels"] = dict(zip(CHANNEL_NAMES, self.board_channels, strict=True))
        return out

    def fingerprint(self) -> str:
        """A stable 12-hex-digit hash of every field of the description."""
        return _hash(self.to_dict())

    def record(self) -> dict[str, Any]:
        """The record of this arm as a real arm (no simulator)."""
        return arm_record(self)

    def replace(self, **changes: Any) -> ArmDescription:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def _flatten(value: Any) -> list[Any]:
    if isinstance(value, tuple):
        return [v for item in value for v in _flatten(item)]
    return [value]


# -- records ----------------------------------------------------------------------------------
def _mechanical(simulator: Mapping[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in simulator.items() if k not in SIMULATOR_NOT_MECHANICAL}


def arm_record(
    description: ArmDescription,
    simulator: Mapping[str, Any] | None = None,
    seed: int | None = None,
) -> dict[str, Any]:
    """The record of a real arm (``simulator`` None) or of a simulated one.

    A simulated arm's fingerprint hashes its description, its mechanics (not noise or
    numerics) and its seed: one simulated arm instance. ``seed`` None is an unknown one.
    """
    record: dict[str, Any] = {"name": description.name, "description": description.to_dict()}
    if simulator is None:
        record["fingerprint"] = description.fingerprint()
        return record
    simulator = {k: _plain(v) for k, v in simulator.items()}
    record["simulator"] = simulator
    record["seed"] = seed
    record["fingerprint"] = _hash(
        {"description": record["description"], "simulator": _mechanical(simulator), "seed": seed}
    )
    return record


def upgrade_record(record: Mapping[str, Any]) -> dict[str, Any]:
    """A record in today's form: legacy single-file records are converted, others kept.

    A legacy record becomes a simulated arm of unknown seed (its fingerprint is new).
    """
    if not record or "description" in record:
        return dict(record)
    if not is_legacy(record):
        return dict(record)
    description, simulator = split_legacy(record)
    return arm_record(ArmDescription.from_dict(description, "legacy record"), simulator, None)


def description_of(record: Mapping[str, Any], where: str = "record") -> ArmDescription:
    """The ``ArmDescription`` of a record; ConfigError if it is malformed or forged.

    The record's fingerprint must match its contents.
    """
    record = upgrade_record(record)
    if "description" not in record:
        raise ConfigError(f"arm record {where}: no 'description' (fields {sorted(record)})")
    description = ArmDescription.from_dict(record["description"], where=where)
    again = (
        arm_record(description, record["simulator"], record.get("seed"))
        if "simulator" in record
        else arm_record(description)
    )
    recorded = record.get("fingerprint")
    if recorded is not None and recorded != again["fingerprint"]:
        raise ConfigError(
            f"arm record {where}: fingerprint {recorded} does not match its contents "
            f"({again['fingerprint']})"
        )
    return description


def is_simulated(record: Mapping[str, Any]) -> bool:
    """True if the record is of a simulated arm."""
    return "simulator" in upgrade_record(record)


def arm_label(record: Mapping[str, Any]) -> str:
    """How messages name an arm: ``'name' (fingerprint)``, simulated ones with the seed."""
    record = upgrade_record(record)
    if not record.get("fingerprint"):
        return "unknown"
    name = record.get("name", "?")
    if "simulator" in record:
        seed = record.get("seed")
        which = "unknown seed" if seed is None else f"seed {seed}"
        return f"simulated '{name}' ({which}, {record['fingerprint']})"
    return f"'{name}' ({record['fingerprint']})"


def arm_differences(expected: Mapping[str, Any], actual: Mapping[str, Any]) -> list[str]:
    """What makes two records different arms, as text: description fields, then mechanics.

    Mechanics are compared only when both arms are simulated; seeds never are.
    """
    want, got = upgrade_record(expected), upgrade_record(actual)
    a, b = want.get("description", {}), got.get("description", {})
    out = [
        f"{name} {a[name]!r} vs {b[name]!r}"
        for name in sorted(set(a) & set(b))
        if a[name] != b[name]
    ]
    if "simulator" in want and "simulator" in got:
        a, b = _mechanical(want["simulator"]), _mechanical(got["simulator"])
        out += [
            f"simulator {name} {a.get(name)!r} vs {b.get(name)!r}"
            for name in sorted(set(a) | set(b))
            if a.get(name) != b.get(name)
        ]
    return out


def same_arm(expected: Mapping[str, Any], actual: Mapping[str, Any]) -> bool:
    """True if the two records are one arm (see ``check_same_arm``)."""
    want, got = upgrade_record(expected), upgrade_record(actual)
    if not want.get("fingerprint") or not got.get("fingerprint"):
        return not want.get("fingerprint") and not got.get("fingerprint")
    if want["fingerprint"] == got["fingerprint"]:
        return True
    return not arm_differences(want, got)


def check_same_arm(
    expected: Mapping[str, Any],
    actual: Mapping[str, Any],
    message: str,
    hint: str = "",
    error: type[SoftarmError] = ConfigError,
) -> None:
    """Raise ``error`` unless two arm records are one arm.

    One arm: the same description and, when both are simulated, the same mechanics (a
    different seed is another instance of that arm; a simulated and a real arm of one
    description are one arm). A record without a fingerprint is an unknown arm.
    ``message`` may name ``{expected}`` and ``{actual}``, the two arms' labels
    (``arm_label``); the fields that differ follow it, then ``hint``.
    """
    if same_arm(expected, actual):
        return
    text = message.format(expected=arm_label(expected), actual=arm_label(actual))
    differences = arm_differences(expected, actual)
    if differences:
        text += f" (differ in {', '.join(differences)})"
    raise error(f"{text}: {hint}" if hint else text)


def load_arm(value: str | Path | None) -> dict[str, Any]:
    """The record of what an ``arm`` parameter or option names.

    ``""`` or None: the packaged description; text starting with ``{``: a record as
    JSON (what bringup passes for a simulated arm); a ``.json`` file: a record; any
    other path: an arm description YAML. The record is checked (``description_of``).
    """
    text = "" if value is None else str(value)
    if text.strip().startswith("{"):
        try:
            record = json.loads(text)
        except json.JSONDecodeError as error:
            raise ConfigError(f"arm record given as JSON is not valid JSON: {error}") from None
        where = "(inline JSON)"
    elif text.endswith(".json"):
        try:
            record = json.loads(Path(text).read_text())
        except OSError as error:
            raise ConfigError(f"arm record {text}: cannot read: {error}") from None
        except json.JSONDecodeError as error:
            raise ConfigError(f"arm record {text}: not valid JSON: {error}") from None
        where = text
    else:
        return ArmDescription.load(text or None).record()
    if not isinstance(record, dict):
        raise ConfigError(f"arm record {where}: expected a JSON object")
    description_of(record, where)
    return upgrade_record(record)
