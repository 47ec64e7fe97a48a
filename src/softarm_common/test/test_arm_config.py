"""The arm configuration file and its fingerprint."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from softarm_common.arm import ArmConfig, check_same_arm, default_config_path
from softarm_common.errors import ConfigError


def test_the_packaged_file_documents_every_parameter_with_the_defaults() -> None:
    text = default_config_path().read_text()
    loaded = ArmConfig.default()
    assert loaded == ArmConfig()
    for name in loaded.to_dict():
        line = re.search(rf"^{name}: .*#\s*(\S+), \w+", text, re.MULTILINE)
        assert line, f"{name} is not documented with a unit and a meaning in arm.yaml"


def test_round_trip_and_fingerprint(tmp_path: Path) -> None:
    config = ArmConfig.default()
    again = ArmConfig.from_dict({**config.to_dict(), "fingerprint": "ignored"})
    assert again == config and again.fingerprint() == config.fingerprint()
    assert re.fullmatch(r"[0-9a-f]{12}", config.fingerprint())
    # Sensors and numerics do not change the arm; its mechanics do.
    assert config.replace(mocap_noise_m=0.001, substep_s=0.1).fingerprint() == (
        config.fingerprint()
    )
    assert config.replace(segment_length_m=0.16).fingerprint() != config.fingerprint()
    path = tmp_path / "arm.yaml"
    path.write_text("segment_length_m: 0.2\nmax_pressure_kpa: 200\n")
    custom = ArmConfig.load(path)
    assert custom.segment_length_m == 0.2 and custom.max_pressure_kpa == 200.0
    assert custom.actuator_offset_m == config.actuator_offset_m


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("max_pressure_kpa: 300\n", "max_pressure_kpa"),
        ("segment_lenght_m: 0.1\n", "unknown parameters .*segment_lenght_m"),
        ("hysteresis_weights: [0.5, 0.6, 0.1]\n", "sum to 1"),
        ("segment_length_m: -1\n", "segment_length_m.*positive"),
        ("mocap_noise_m: .nan\n", "finite"),
        ("segment_length_m: [1, 2\n", "not valid YAML"),
    ],
)
def test_bad_files_are_rejected_with_the_parameter_named(
    tmp_path: Path, text: str, message: str
) -> None:
    path = tmp_path / "arm.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        ArmConfig.load(path)
    with pytest.raises(ConfigError, match="cannot read"):
        ArmConfig.load(tmp_path / "missing.yaml")


def test_records_round_trip_and_name_what_differs() -> None:
    config = ArmConfig.default()
    record = config.record()
    assert record == {**config.to_dict(), "fingerprint": config.fingerprint()}
    assert ArmConfig.from_record(record) == config
    with pytest.raises(ConfigError, match="does not match its parameters"):
        ArmConfig.from_record({**record, "fingerprint": "0123456789ab"})
    check_same_arm(record, config.replace(mocap_noise_m=0.01).record(), "never")
    other = config.replace(segment_length_m=0.16, saturation_kpa=160.0).record()
    with pytest.raises(ConfigError) as raised:
        check_same_arm(record, other, "arm {expected} is not {actual}", "use the right arm")
    assert str(raised.value) == (
        f"arm {record['fingerprint']} is not {other['fingerprint']} (differ in "
        "saturation_kpa 150.0 vs 160.0, segment_length_m 0.15 vs 0.16): use the right arm"
    )
    with pytest.raises(ConfigError, match="arm unknown is not"):
        check_same_arm({}, record, "arm {expected} is not {actual}")
