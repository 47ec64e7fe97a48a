"""The arm description file, its fingerprint, and arm records."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml

from softarm_common.arm import (
    LEGACY_DEFAULTS,
    ArmDescription,
    arm_label,
    arm_record,
    check_same_arm,
    default_config_path,
    description_of,
    load_arm,
    upgrade_record,
)
from softarm_common.errors import ConfigError

NEW_ARM = {
    "name": "bench-0142",
    "segment_lengths_m": [0.14, 0.10],
    "actuator_offsets_m": [0.02, 0.018],
    "actuator_angles_deg": [[0, 120, 240], [60, 180, 300]],
    "tool_length_m": 0.03,
    "board_channels": {"s1_a": 0, "s1_b": 1, "s1_c": 2, "s2_a": 3, "s2_b": 4, "s2_c": 5},
    "max_pressure_kpa": 200,
    "gravity_direction": [0, 0, -1],
}


def test_the_packaged_file_documents_every_field_with_the_defaults() -> None:
    text = default_config_path().read_text()
    loaded = ArmDescription.default()
    assert loaded == ArmDescription()
    for name in loaded.to_dict():
        line = re.search(rf"^{name}: .*#\s*(\S+), \w+", text, re.MULTILINE)
        assert line, f"{name} is not documented with a unit and a meaning in arm.yaml"


def test_a_new_arm_round_trips_and_its_fingerprint_covers_every_field(tmp_path: Path) -> None:
    path = tmp_path / "arm.yaml"
    path.write_text(yaml.safe_dump(NEW_ARM))
    arm = ArmDescription.load(path)
    assert arm.segment_lengths_m == (0.14, 0.10) and arm.max_pressure_kpa == 200.0
    assert arm.actuator_angles_deg[1] == (60.0, 180.0, 300.0)
    assert ArmDescription.from_dict(arm.to_dict()) == arm
    assert re.fullmatch(r"[0-9a-f]{12}", arm.fingerprint())
    changes = {
        "name": "bench-0143",
        "segment_lengths_m": (0.14, 0.11),
        "actuator_offsets_m": (0.02, 0.02),
        "actuator_angles_deg": ((0, 120, 240), (0, 120, 240)),
        "tool_length_m": 0.0,
        "board_channels": (1, 0, 2, 3, 4, 5),
        "max_pressure_kpa": 150.0,
        "gravity_direction": (0, -1, 0),
    }
    assert set(changes) == set(arm.to_dict())
    for name, value in changes.items():
        assert arm.replace(**{name: value}).fingerprint() != arm.fingerprint(), name
    assert arm.record() == {
        "name": "bench-0142",
        "description": arm.to_dict(),
        "fingerprint": (arm.fingerprint()),
    }


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"max_pressure_kpa": 300}, "max_pressure_kpa"),
        ({"segment_lenghts_m": [0.1, 0.1]}, "unknown fields .*segment_lenghts_m"),
        ({"segment_lengths_m": [0.14]}, "segment_lengths_m.*two positive"),
        ({"segment_lengths_m": [0.14, -0.1]}, "segment_lengths_m.*two positive"),
        ({"actuator_angles_deg": [[0, 120, 240]]}, "actuator_angles_deg"),
        ({"board_channels": {"s1_a": 0}}, "board_channels.*exactly the channels"),
        ({"board_channels": [0, 0, 1, 2, 3, 4]}, "board_channels.*once"),
        ({"tool_length_m": -0.01}, "tool_length_m"),
        ({"gravity_direction": [0, 0, 0]}, "gravity_direction"),
        ({"name": ""}, "name"),
        ({"tool_length_m": float("nan")}, "finite"),
    ],
)
def test_bad_descriptions_are_refused_with_the_field_named(
    tmp_path: Path, change: dict, message: str
) -> None:
    path = tmp_path / "arm.yaml"
    path.write_text(yaml.safe_dump({**NEW_ARM, **change}))
    with pytest.raises(ConfigError, match=message):
        ArmDescription.load(path)


def test_missing_fields_unreadable_files_and_other_kinds_of_file(tmp_path: Path) -> None:
    path = tmp_path / "arm.yaml"
    path.write_text(yaml.safe_dump({k: v for k, v in NEW_ARM.items() if k != "tool_length_m"}))
    with pytest.raises(ConfigError, match=r"missing fields \['tool_length_m'\]"):
        ArmDescription.load(path)
    with pytest.raises(ConfigError, match="cannot read"):
        ArmDescription.load(tmp_path / "missing.yaml")
    path.write_text("segment_lengths_m: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        ArmDescription.load(path)
    # An old single-file configuration says how to convert it.
    path.write_text("segment_length_m: 0.2\nmax_pressure_kpa: 200\n")
    with pytest.raises(ConfigError, match=r"old single-file .*softarm_arm convert .*arm\.yaml"):
        ArmDescription.load(path)
    path.write_text("arm: ''\nsaturation_kpa: 150\n")
    with pytest.raises(ConfigError, match="simulator file"):
        ArmDescription.load(path)


def test_records_name_both_arms_and_what_differs() -> None:
    packaged = ArmDescription.default().record()
    new = ArmDescription.from_dict(NEW_ARM).record()
    check_same_arm(packaged, dict(packaged), "never")
    with pytest.raises(ConfigError) as raised:
        check_same_arm(packaged, new, "arm {expected} is not {actual}", "use the right arm")
    text = str(raised.value)
    assert text.startswith(
        f"arm 'softarm-default' ({packaged['fingerprint']}) is not 'bench-0142' "
        f"({new['fingerprint']}) (differ in "
    )
    assert "segment_lengths_m [0.15, 0.15] vs [0.14, 0.1]" in text
    assert "name 'softarm-default' vs 'bench-0142'" in text and text.endswith("use the right arm")
    with pytest.raises(ConfigError, match="arm unknown is not"):
        check_same_arm({}, packaged, "arm {expected} is not {actual}")


def test_simulated_records_carry_mechanics_and_seed() -> None:
    arm = ArmDescription.default()
    mechanics = {"saturation_kpa": 150.0, "mocap_noise_m": 0.0003}
    zero, one = arm_record(arm, mechanics, 0), arm_record(arm, mechanics, 1)
    # The seed is the instance: another fingerprint, the same arm.
    assert zero["fingerprint"] != one["fingerprint"] != arm.fingerprint()
    assert arm_label(one) == f"simulated 'softarm-default' (seed 1, {one['fingerprint']})"
    check_same_arm(zero, one, "never")
    # Noise is no part of the arm; the mechanics are, when both are simulated.
    noisy = arm_record(arm, {**mechanics, "mocap_noise_m": 0.01}, 0)
    assert noisy["fingerprint"] == zero["fingerprint"]
    stiffer = arm_record(arm, {**mechanics, "saturation_kpa": 160.0}, 0)
    with pytest.raises(ConfigError, match=r"differ in simulator saturation_kpa 150.0 vs 160.0"):
        check_same_arm(zero, stiffer, "{expected} vs {actual}")
    # A simulation of a description and the real arm it describes are one arm.
    check_same_arm(zero, arm.record(), "never")
    # A forged record is refused.
    with pytest.raises(ConfigError, match="does not match its contents"):
        description_of({**zero, "seed": 5})


def test_load_arm_reads_descriptions_and_records(tmp_path: Path) -> None:
    assert load_arm("") == ArmDescription.default().record()
    path = tmp_path / "arm.yaml"
    path.write_text(yaml.safe_dump(NEW_ARM))
    record = load_arm(str(path))
    assert load_arm(json.dumps(record)) == record
    (tmp_path / "arm.json").write_text(json.dumps(record))
    assert load_arm(str(tmp_path / "arm.json")) == record
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_arm("{not json")


def test_legacy_records_are_read_as_simulated_arms_of_unknown_seed() -> None:
    legacy = {**LEGACY_DEFAULTS, "segment2_twist_deg": 30.0, "fingerprint": "1048999ff18e"}
    record = upgrade_record(legacy)
    arm = description_of(record)
    assert arm.segment_lengths_m == (0.15, 0.15) and arm.name == "converted"
    assert arm.actuator_angles_deg == ((0.0, 120.0, 240.0), (30.0, 150.0, 270.0))
    assert record["seed"] is None and record["simulator"]["saturation_kpa"] == 150.0
    assert "unknown seed" in arm_label(record)
