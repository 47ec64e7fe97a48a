"""softarm bag info on a bag our recorder wrote with known content, and on broken files."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from bagrecord import publish_streams, record
from harness import Launcher, Probe, executable, fresh_log_dir
from softarm_msgs.msg import PressureCommand


def info(path: Path) -> subprocess.CompletedProcess:
    command = [str(executable("softarm_tools", "softarm")), "bag", "info", str(path)]
    return subprocess.run(command, capture_output=True, text=True, timeout=30, check=False)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory, probe: Probe) -> Path:
    """20 pressure commands at 20 Hz and 50 Strings at 50 Hz, recorded by our recorder."""
    streams = {
        "/softarm/pressure_command": (
            PressureCommand,
            [(i * 0.05, PressureCommand(pressure_kpa=[float(i)] * 6)) for i in range(20)],
        ),
        "/chatter": (String, [(i * 0.02, String(data=f"#{i}")) for i in range(50)]),
    }
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    launcher = Launcher(fresh_log_dir("bag_info"))
    try:
        return record(
            launcher,
            tmp_path_factory.mktemp("recorded"),
            "known",
            list(streams),
            lambda recorder: publish_streams(probe, recorder, streams, qos),
        )
    finally:
        launcher.stop_all()


def rate_of(text: str, topic: str) -> float:
    match = re.search(rf"Topic: {re.escape(topic)} \|.*?\| Rate: ([0-9.]+) Hz", text)
    assert match, text
    return float(match.group(1))


def test_counts_rates_types_and_losses_of_a_recorded_bag(recorded: Path) -> None:
    result = info(recorded)
    assert result.returncode == 0, result.stderr
    text = result.stdout
    assert "Messages:          70" in text
    assert "Storage id:        mcap (rosbag2 metadata version 9)" in text
    assert (
        "Topic: /softarm/pressure_command | Type: softarm_msgs/msg/PressureCommand | Count: 20"
        in text
    )
    assert "Topic: /chatter | Type: std_msgs/msg/String | Count: 50" in text
    assert rate_of(text, "/softarm/pressure_command") == pytest.approx(20, rel=0.1)
    assert rate_of(text, "/chatter") == pytest.approx(50, rel=0.1)
    assert text.count("| Lost: 0") == 2
    assert "Lost messages:     0" in text
    duration = float(re.search(r"Duration:\s+([0-9.]+)s", text).group(1))
    assert duration == pytest.approx(0.98, abs=0.1)
    # A lone file of the bag reads the same from its summary.
    (file,) = recorded.glob("*.mcap")
    alone = info(file)
    assert alone.returncode == 0, alone.stderr
    assert "Messages:          70" in alone.stdout
    assert rate_of(alone.stdout, "/chatter") == pytest.approx(rate_of(text, "/chatter"))


def test_truncated_and_foreign_files_are_clear_errors(recorded: Path, tmp_path: Path) -> None:
    (file,) = recorded.glob("*.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(file.read_bytes()[: file.stat().st_size // 2])
    result = info(cut)
    assert result.returncode == 2
    assert result.stderr.startswith(f"softarm: error: {cut}: truncated")
    assert result.stdout == ""
    foreign = tmp_path / "photo.mcap"
    foreign.write_bytes(b"\xff\xd8\xff\xe0" + bytes(100))
    result = info(foreign)
    assert result.returncode == 2
    assert f"{foreign}: not an MCAP file" in result.stderr
