"""A lock-step campaign through the real nodes: collector, fake_hardware, recorder.

200 frames (600 s of arm time) in simulated time, recorded into a bag and turned
into a dataset of exactly 200 frames whose commands are the schedule's. The full
13,000-frame campaign is the same test, slow, run with SOFTARM_FULL_CAMPAIGN=1.
"""

from __future__ import annotations

import json
import os
import re
import signal
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rosbags.rosbag2 import Reader

from bagrecord import start_recorder
from softarm_bag import BagMetadata, read_messages
from softarm_common.arm import ArmDescription
from softarm_common.ros import COMMAND_QOS
from softarm_ik.data.campaign import CollectionConfig, Schedule
from softarm_ik.data.dataset import from_bags
from softarm_msgs.msg import PressureCommand

NS = "/softarm"


def test_a_lockstep_campaign_records_into_a_dataset_of_every_frame(launch, tmp_path) -> None:
    run_campaign(launch, tmp_path, 200)


@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.skipif(
    not os.environ.get("SOFTARM_FULL_CAMPAIGN"), reason="set SOFTARM_FULL_CAMPAIGN=1 (minutes)"
)
def test_the_full_13000_frame_campaign(launch, tmp_path) -> None:
    started = time.monotonic()
    run_campaign(launch, tmp_path, 13_000)
    print(f"13,000-frame campaign and dataset: {time.monotonic() - started:.1f} s wall")


def test_an_interrupted_campaign_exits_130_and_reports_it(launch, probe, tmp_path) -> None:
    """Ctrl-C mid-campaign: exit 130 (not 0, which would pass the bag off as whole)."""
    commands = probe.subscribe(PressureCommand, f"{NS}/pressure_command", COMMAND_QOS)
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics", 100)
    hardware, recorder, collector = start_campaign(launch, tmp_path, 100_000)
    commands.wait_for(count=20, timeout=60)
    assert collector.stop(signal.SIGINT, timeout=20) == 130
    said = re.search(r"campaign interrupted: resume with (start_frame:=\d+.*)", collector.log())
    assert said
    # Its last status on /diagnostics says so too, sent as it closed.
    array = diagnostics.wait(lambda a: _interrupted(a) is not None, 10)
    status = _interrupted(array)
    assert status.level == DiagnosticStatus.WARN
    assert re.fullmatch(
        rf"interrupted: \d+/100000 done; resume with {re.escape(said[1].strip())}", status.message
    ), status.message
    assert recorder.stop() == 0
    assert hardware.stop() == 0
    reports = list(read_messages(tmp_path / "campaign", {f"{NS}/campaign_report": "r"}))
    report = json.loads(reports[-1].data[8:].rstrip(b"\x00").decode())
    assert report["outcome"] == "interrupted"
    assert 0 < report["frames"]["done"] < report["frames"]["total"] == 100_000


def _interrupted(array: DiagnosticArray) -> DiagnosticStatus | None:
    """The collector's status in ``array`` if it says the campaign was interrupted."""
    for status in array.status:
        if status.name == f"{NS}/collector" and status.message.startswith("interrupted"):
            return status
    return None


def start_campaign(launch, tmp_path, frames: int):
    """fake_hardware (lock-step), a recorder of the campaign topics, and a collector."""
    hardware = launch.node(
        "softarm_sim", "fake_hardware", namespace=NS, params={"pose_reliable": True}
    )
    recorder = start_recorder(
        launch,
        tmp_path,
        "campaign",
        ["pressure_command", "valve_state", "tip_pose", "campaign_report"],
        namespace=NS,
        use_sim_time=True,
    )
    recorder.wait_for_log(f"recording {NS}/valve_state", timeout=30)
    recorder.wait_for_log(f"recording {NS}/tip_pose", timeout=30)
    collector = launch.node(
        "softarm_ik",
        "collector",
        namespace=NS,
        params={
            "use_sim_time": True,
            "n_frames": frames,
            "seed": 5,
            "min_subscribers": 2,
            "wait_for_data": False,  # lock-step: nothing moves before the first command
        },
    )
    return hardware, recorder, collector


def run_campaign(launch, tmp_path, frames: int) -> None:
    hardware, recorder, collector = start_campaign(launch, tmp_path, frames)
    assert collector.wait(30 + frames * 0.5) == 0
    log = collector.log()
    assert f"{frames}/{frames} done" in log and "campaign done" in log
    assert recorder.stop() == 0
    assert hardware.stop() == 0

    bag = tmp_path / "campaign"
    with Reader(bag) as reader:
        counts = {c.topic: 0 for c in reader.connections}
        for connection, _t, _raw in reader.messages():
            counts[connection.topic] += 1
    assert counts[f"{NS}/pressure_command"] == frames
    info = BagMetadata.read(bag)
    assert json.loads(info.custom_data["softarm_lost_messages"]) == {t: 0 for t in counts}

    data = from_bags([bag])
    assert len(data) == frames and data.n_episodes == 1
    # The commands are the schedule's, frame by frame, one period apart in sim time.
    expected = Schedule(CollectionConfig(), seed=5).frames(0, frames)
    assert np.array_equal(data.commanded_kpa, expected)
    assert np.allclose(data.time_s, 1.0 + 3.0 * np.arange(frames))
    # The bag says how they were drawn (its collector's report), down to their noise.
    schedule = {**CollectionConfig().to_dict(), "seed": 5}
    assert data.provenance["episodes"][0]["collection"] == schedule
    assert data.campaign_noise_kpa == CollectionConfig().noise_kpa
    assert data.valid.mean() > 0.9
    assert np.isfinite(data.measured_kpa).all()
    # The valves followed: the measured pressure at the end of a frame is near its command.
    assert np.median(np.abs(data.measured_kpa - data.commanded_kpa)) < 10.0
    assert data.fingerprint == ArmDescription.default().fingerprint()  # the recorder's default
    assert np.ptp(data.tip_position_m[data.valid], axis=0).max() > 0.05
