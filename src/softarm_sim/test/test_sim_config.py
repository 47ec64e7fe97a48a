"""The simulator file: mechanics beside an arm description, and the old format's converter."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from softarm_common.arm import LEGACY_DEFAULTS, ArmDescription
from softarm_common.errors import ConfigError
from softarm_sim import SimulatedArm, SimulatorConfig
from softarm_sim.armfile import main as softarm_arm
from softarm_sim.config import default_simulator_path


def test_the_packaged_file_documents_every_field_and_plays_the_packaged_arm() -> None:
    text = default_simulator_path().read_text()
    loaded = SimulatorConfig.default()
    assert loaded == SimulatorConfig() and loaded.arm == ArmDescription.default()
    for name in ["arm", *loaded.mechanics()]:
        line = re.search(rf"^{name}: .*#\s*(\S+), \w+", text, re.MULTILINE)
        assert line, f"{name} is not documented with a unit and a meaning in sim_arm.yaml"


def test_a_simulator_file_names_its_description_relative_to_itself(tmp_path: Path) -> None:
    arm = ArmDescription.default().replace(name="bench", segment_lengths_m=(0.14, 0.10))
    (tmp_path / "arms").mkdir()
    (tmp_path / "arms/bench.yaml").write_text(yaml.safe_dump(arm.to_dict()))
    sim = tmp_path / "sim.yaml"
    sim.write_text("arm: arms/bench.yaml\nsaturation_kpa: 160\n")
    config = SimulatorConfig.load(sim)
    assert config.arm == arm and config.saturation_kpa == 160.0
    assert config.creep_fraction == SimulatorConfig().creep_fraction
    # A description alone is played with the packaged mechanics.
    alone = SimulatorConfig.load(tmp_path / "arms/bench.yaml")
    assert alone == SimulatorConfig().replace(arm=arm)
    assert config.fingerprint(0) != alone.fingerprint(0) != alone.fingerprint(1)
    assert SimulatorConfig.from_record(config.record(3)) == config


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("saturation_kpa: 150\n", "needs 'arm:'"),
        ("arm: ''\nsaturaton_kpa: 1\n", "unknown fields .*saturaton_kpa"),
        ("arm: ''\nmax_pressure_kpa: 200\n", "belong in the arm description"),
        ("arm: ''\nhysteresis_weights: [0.5, 0.6, 0.1]\n", "sum to 1"),
        ("arm: ''\nsubstep_s: -1\n", "substep_s.*positive"),
        ("arm: missing.yaml\n", "cannot read"),
        ("segment_length_m: 0.2\n", "old single-file.*softarm_arm convert"),
    ],
)
def test_bad_simulator_files_are_refused_with_the_field_named(
    tmp_path: Path, text: str, message: str
) -> None:
    path = tmp_path / "sim.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        SimulatorConfig.load(path)


def test_an_old_file_converts_to_a_description_and_a_simulator_that_simulate_alike(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    old = tmp_path / "old.yaml"
    old.write_text(yaml.safe_dump(LEGACY_DEFAULTS))
    out = tmp_path / "converted"
    assert (
        softarm_arm(["convert", str(old), "--name", "softarm-default", "--out-dir", str(out)]) == 0
    )
    assert "wrote" in capsys.readouterr().out
    converted = SimulatorConfig.load(out / "sim_arm.yaml")
    assert converted == SimulatorConfig.default()
    assert softarm_arm(["convert", str(old), "--name", "x", "--out-dir", str(out)]) == 2
    assert "exists already" in capsys.readouterr().err
    # Bit for bit the same arm as the packaged one.
    rng = np.random.default_rng(0)
    a, b = SimulatedArm(converted, seed=4), SimulatedArm(SimulatorConfig.default(), seed=4)
    for _ in range(20):
        command = rng.uniform(0, 250, 6)
        a.step(command, 3.0)
        b.step(command, 3.0)
        assert a.tip_position_m.tobytes() == b.tip_position_m.tobytes()
    assert softarm_arm(["show", str(out / "sim_arm.yaml"), "--seed", "4"]) == 0
    assert f"seed 4, {b.fingerprint}" in capsys.readouterr().out
