"""Node command lines: one argv shape for every process that runs a node."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from softarm_common.errors import ConfigError
from softarm_common.launching import find_executable, node_command, write_params_file


def test_node_command_puts_rules_after_ros_args(tmp_path: Path) -> None:
    params = write_params_file(tmp_path / "p.yaml", {"rate_hz": 50.0, "topics": ["/a"]})
    assert yaml.safe_load(params.read_text()) == {
        "/**": {"ros__parameters": {"rate_hz": 50.0, "topics": ["/a"]}}
    }
    argv = node_command(
        [Path("/x/node"), "--flag"],
        namespace="/softarm",
        name="n",
        remap={"a": "b"},
        params_file=params,
    )
    assert argv == [
        "/x/node",
        "--flag",
        "--ros-args",
        "-r",
        "__ns:=/softarm",
        "-r",
        "__node:=n",
        "-r",
        "a:=b",
        "--params-file",
        str(params),
    ]
    assert node_command(["/x/node"]) == ["/x/node"]


def test_find_executable_searches_the_prefixes(tmp_path: Path) -> None:
    exe = tmp_path / "lib" / "pkg" / "tool"
    exe.parent.mkdir(parents=True)
    exe.write_text("#!/bin/sh\n")
    exe.chmod(0o755)
    assert find_executable("pkg", "tool", prefixes=[tmp_path]) == exe
    with pytest.raises(ConfigError, match="no executable 'other' of package 'pkg'"):
        find_executable("pkg", "other", prefixes=[tmp_path])
