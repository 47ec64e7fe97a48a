"""The foundation: our interfaces cross processes intact, setup is idempotent."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import psutil
import pytest

from harness import ROOT, Probe, executable, loopback
from softarm_common.ros import COMMAND_QOS, from_stamp, to_stamp

NODES = Path(__file__).parent / "nodes"


def test_interfaces_are_installed_with_their_constants() -> None:
    from softarm_msgs.msg import ControllerState, PressureCommand, ValveState

    assert (
        ValveState.OK,
        ValveState.VENTED_WATCHDOG,
        ValveState.VENTED_COMMAND,
        ValveState.DEVICE_ERROR,
        ValveState.ESTOP,
    ) == (0, 1, 2, 3, 4)
    assert len(PressureCommand().pressure_kpa) == 6
    state = ValveState()
    assert len(state.commanded_kpa) == 6 and len(state.measured_kpa) == 6
    assert ControllerState().closed_loop is False
    for name in ("PressureCommand", "ValveState", "ControllerState"):
        assert (ROOT / "install/softarm_msgs/share/softarm_msgs/msg" / f"{name}.msg").exists()


def test_a_pressure_command_crosses_processes_intact(launch, probe: Probe) -> None:
    from softarm_msgs.msg import PressureCommand

    echo = launch.script(NODES / "pressure_echo.py")
    received = probe.subscribe(PressureCommand, "pressure_echo", COMMAND_QOS)
    publisher = probe.publisher(PressureCommand, "pressure_command", COMMAND_QOS)
    probe.wait_for_subscribers(publisher)
    sent = PressureCommand()
    sent.header.frame_id = "softarm_base"
    sent.header.stamp = to_stamp(1_765_000_000_123_456_789)
    sent.pressure_kpa = [0.0, 12.5, 250.0, 1e-3, 99.99, math.pi]
    # The echo's publisher may match us a moment after its subscription matched.
    deadline = time.monotonic() + 20
    while not received.messages and time.monotonic() < deadline:
        publisher.publish(sent)
        time.sleep(0.1)
    got = received.wait()
    assert list(got.pressure_kpa) == list(sent.pressure_kpa)
    assert got.header.frame_id == "softarm_base"
    assert from_stamp(got.header.stamp) == 1_765_000_000_123_456_789

    # The node process talks to loopback only and stops cleanly on SIGINT.
    process = psutil.Process(echo.pid)
    remote = [c.raddr.ip for c in process.net_connections(kind="inet") if c.raddr]
    assert loopback(remote), remote
    assert process.environ()["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert echo.stop(signal.SIGINT) == 0


def test_each_module_has_its_own_domain(ros_domain: int) -> None:
    assert os.environ["ROS_DOMAIN_ID"] == str(ros_domain)
    assert 100 <= ros_domain < 200


def test_fix_ros_exports_rewrites_foreign_paths_once(tmp_path: Path) -> None:
    import sys

    sys.path.insert(0, str(ROOT / "tools"))
    import fix_ros_exports

    cmake = tmp_path / "share/pkg/cmake/export_pkg__rosidl_generator_pyExport.cmake"
    cmake.parent.mkdir(parents=True)
    cmake.write_text(
        'INTERFACE_INCLUDE_DIRECTORIES "/opt/python/cp311-cp311/include/python3.11;'
        '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"\n'
    )
    assert fix_ros_exports.fix(tmp_path) == 1
    text = cmake.read_text()
    assert "/opt/python" not in text
    assert Path(text.split('"')[1].split(";")[1]).is_dir()
    assert fix_ros_exports.fix(tmp_path) == 0
    assert cmake.read_text() == text


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_second_setup_is_a_fast_no_op() -> None:
    start = time.monotonic()
    result = subprocess.run(
        ["make", "-C", str(ROOT), "setup"], capture_output=True, text=True, check=True
    )
    assert time.monotonic() - start < 5
    assert "Nothing to be done" in result.stdout
    assert (ROOT / "install/.softarm-built").exists()


SCRIPTS = sorted(ROOT.glob("src/*/scripts/*"))


def _top_level_imports(import_profile: str) -> list[str]:
    """The modules a process imported itself, in order, from ``-X importtime`` output."""
    names = []
    for line in import_profile.splitlines():
        name = line.rsplit("|", 1)[-1]
        if line.startswith("import time:") and not name.startswith("  "):
            names.append(name.strip())
    return names


def _module_run_by(script: Path) -> str:
    """The module whose ``main`` the script runs."""
    return next(
        line.split()[1]
        for line in script.read_text().splitlines()
        if line.startswith("from ") and line.endswith(" import main")
    )


def test_every_node_module_has_a_plain_script() -> None:
    """A node added as a console script would pay for importlib.metadata (docs/architecture.md)."""
    nodes = {path.stem for path in ROOT.glob("src/*/*/*_node.py")}
    run = {_module_run_by(script).rsplit(".", 1)[1] for script in SCRIPTS}
    assert nodes and nodes <= run, nodes - run


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda path: path.name)
def test_a_session_executable_imports_its_module_and_nothing_first(
    script: Path, tmp_path: Path
) -> None:
    """Installed where ``ros2 run`` looks, it runs the node's main with no entry-point lookup."""
    installed = executable(script.parent.parent.name, script.name)
    assert installed.read_text() == script.read_text()
    args = ["--help"] if script.name == "bringup" else ["--ros-args", "-p", "no_such_parameter:=1"]
    result = subprocess.run(
        [str(installed), *args],
        check=False,
        cwd=tmp_path,
        env={**os.environ, "PYTHONPROFILEIMPORTTIME": "1"},
        capture_output=True,
        text=True,
        timeout=60,
    )
    module = _module_run_by(script)
    top = _top_level_imports(result.stderr)
    assert module in top and "importlib.metadata" not in top[: top.index(module) + 1], top
    if script.name == "bringup":
        assert result.returncode == 0 and "usage: bringup" in result.stdout
    else:
        assert result.returncode == 2 and f"{script.name}: error:" in result.stderr
