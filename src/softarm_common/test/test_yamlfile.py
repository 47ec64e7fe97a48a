"""load_yaml: safe_load's result, and a key given twice refused with both lines."""

from __future__ import annotations

import pytest
import yaml

from softarm_common.arm import read_yaml_mapping
from softarm_common.errors import ConfigError
from softarm_common.yamlfile import load_yaml

TEXT = """\
nodes:
  - package: softarm_driver
    parameters:
      max_pressure_kpa: 120.0  # new wearer
      host: 127.0.0.1
      max_pressure_kpa: 250.0
"""


def test_a_document_without_repeats_loads_as_safe_load_does() -> None:
    text = "a: 1\nb: [x, {c: 2, d: null}]\nsame: {a: 1}\nother: {a: 2}\n"
    assert load_yaml(text) == yaml.safe_load(text)


def test_a_key_given_twice_is_refused_with_both_lines() -> None:
    assert yaml.safe_load(TEXT)["nodes"][0]["parameters"]["max_pressure_kpa"] == 250.0
    with pytest.raises(
        yaml.YAMLError, match=r"'max_pressure_kpa' is given twice \(first on line 4\)"
    ) as caught:
        load_yaml(TEXT)
    assert "line 6" in str(caught.value)


def test_a_user_file_with_a_repeated_key_is_a_config_error_naming_it(tmp_path) -> None:
    path = tmp_path / "arm.yaml"
    path.write_text("name: bench\nsegments: 2\nname: other\n")
    with pytest.raises(
        ConfigError, match=r"(?s)arm .*arm.yaml: not valid YAML: .*'name' is given twice"
    ):
        read_yaml_mapping(path, "arm")


def test_merge_keys_load_and_override_as_in_safe_load() -> None:
    text = "base: &b {a: 1, c: 2}\nx:\n  <<: *b\n  a: 3\n"
    assert (
        load_yaml(text)
        == yaml.safe_load(text)
        == {
            "base": {"a": 1, "c": 2},
            "x": {"a": 3, "c": 2},
        }
    )
