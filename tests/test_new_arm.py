"""Rehearsing a new arm: docs/real-arm.md step by step, against fake devices.

``fake_hardware``'s devices interface plays the "real" arm: a Modbus valve board and
a VRPN server on 127.0.0.1, streaming a Y-up world in millimetres, and an arm whose
description is not the packaged one (segments of 0.14 and 0.10 m). Everything else
runs as on the wearable computer, through ``bringup`` with the shipped real-arm
configurations, copied and edited exactly as docs/real-arm.md says (addresses, ports,
``up_axis``, and the arm's description beside them). Only the campaign's length and
period are set on the command line, to keep the rehearsal short; the arm runs in
real time (no simulated clock), as a real one does.

Then: the short campaign's bag into a dataset, a tiny training, and tracking on the
same arm; the model must be accepted there and refused on the packaged arm.
"""

from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from harness import Launcher, executable, wait_until
from softarm_bringup.supervisor import config_path
from softarm_common.arm import ArmDescription
from softarm_ik.control import runtime
from softarm_ik.data.dataset import Dataset
from softarm_ik.evaluation.scoring import read_tracking

#: The new arm: another name, other segment lengths.
NEW_ARM = ArmDescription.default().replace(name="rehearsal-0142", segment_lengths_m=(0.14, 0.10))
FRAMES = 360
PERIOD_S = 0.2  # real time: 360 frames in 72 s (the real campaign has 3 s)


#: Where each command of the walkthrough is installed (in this checkout).
COMMANDS = {
    "bringup": ("softarm_bringup", "bringup"),
    "softarm": ("softarm_tools", "softarm"),
    "softarm_dataset": ("softarm_ik", "softarm_dataset"),
    "softarm_train": ("softarm_ik", "softarm_train"),
}


def command_line(command: list[str]) -> list[str]:
    """The command with its executable found in this checkout's install."""
    return [str(executable(*COMMANDS[command[0]])), *command[1:]]


def run(command: list[str], cwd: Path, timeout: float = 120.0) -> tuple[int, str]:
    """Run a command in ``cwd``; its exit code and everything it printed."""
    result = subprocess.run(
        command_line(command),
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
        stdin=subprocess.DEVNULL,
    )
    return result.returncode, result.stdout + result.stderr


def edited(name: str, work: Path, modbus: int, vrpn: int) -> Path:
    """A copy of a shipped real-arm configuration with the edits docs/real-arm.md names."""
    data = yaml.safe_load(config_path(name).read_text())
    assert data["arm"] == "my_arm.yaml"  # the description written beside the copy
    for node in data["nodes"]:
        parameters = node["parameters"]
        if node["executable"] == "valve_bridge":
            parameters.update(host="127.0.0.1", port=modbus)
        if node["executable"] == "mocap_node":
            parameters.update(host="127.0.0.1", port=vrpn, position_scale=0.001, up_axis="y_up")
            parameters.update(tip_body="arm_tip", base_body="arm_base")
    copy = work / f"my_{name}.yaml"
    copy.write_text(yaml.safe_dump(data, sort_keys=False))
    return copy


@pytest.mark.timeout(400)
def test_a_new_arm_from_campaign_to_tracking(launch: Launcher, tmp_path: Path) -> None:
    work = tmp_path / "arm"
    work.mkdir()
    # The arm's description, as a user writes it (docs/real-arm.md, step 3).
    (work / "my_arm.yaml").write_text(yaml.safe_dump(NEW_ARM.to_dict(), sort_keys=False))

    # The "real" arm: its simulator file names the description; the mocap is Y-up, mm.
    (work / "sim_my_arm.yaml").write_text("arm: my_arm.yaml\n")
    hardware = launch.node(
        "softarm_sim",
        "fake_hardware",
        params={
            "interface": "devices",
            "arm": str(work / "sim_my_arm.yaml"),
            "seed": 3,
            "real_time_factor": 1.0,
            "pose_rate_hz": 100.0,
            "vrpn_position_scale": 0.001,
            "vrpn_up_axis": "y_up",
        },
        namespace="/rehearsal_hardware",
    )
    log = hardware.wait_for_log("fake hardware (", timeout=30)
    modbus, vrpn = (
        int(p) for p in re.search(r"127\.0\.0\.1:(\d+).*127\.0\.0\.1:(\d+)", log).groups()
    )
    assert "'rehearsal-0142'" in log

    # Step 2: the mocap stream checked, with the scale and up axis mocap_node will use.
    code, out = run(
        [
            "softarm", "mocap", "check", "--port", str(vrpn), "--seconds", "1.5",
            "--position-scale", "0.001", "--up-axis", "y",
        ],
        work,
        timeout=30,
    )  # fmt: skip
    assert code == 0, out
    assert "plausible" in out

    # Step 4: the campaign, through bringup; a person enables the valves.
    campaign = edited("real_arm_campaign", work, modbus, vrpn)
    started = time.monotonic()
    bringup = subprocess.Popen(
        command_line([
            "bringup", str(campaign), "--quiet", "--log-dir", str(work / "log/campaign"),
            "--set", f"collector.n_frames={FRAMES}", "--set", f"collector.period_s={PERIOD_S}",
            # 0.2-s frames are shorter than the valves settle (time constants 0.15 to
            # 0.25 s): the rehearsal does not judge the frames' pressures; the
            # collector's fault handling is test_campaign_faults'.
            "--set", "collector.watch_valves=false",
            "--set", "collector.max_pose_age_s=0.1", "--set", "collector.settle_s=0.05",
        ]),
        cwd=work,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )  # fmt: skip
    try:
        bridge_log = work / "log/campaign/valve_bridge.log"
        wait_until(
            lambda: bridge_log.exists() and "valve bridge to" in bridge_log.read_text(),
            30,
            "the valve bridge up",
        )
        code, out = run(["softarm", "valves", "enable"], work, timeout=30)
        assert code == 0, out
        output = bringup.communicate(timeout=FRAMES * PERIOD_S + 90)[0]
    finally:
        if bringup.poll() is None:
            bringup.kill()
    assert bringup.returncode == 0, output
    print(f"campaign: {time.monotonic() - started:.0f} s")
    recorder_log = (work / "log/campaign/recorder.log").read_text()
    assert "arm 'rehearsal-0142'" in recorder_log

    # Step 5: dataset and training take the arm from the bag.
    code, out = run(
        [
            "softarm_dataset", "bags/campaign", "-o", "campaign.npz", "--settle-s", "0.05",
            "--tolerance-kpa", "250", "--max-pose-age-s", "0.1",
        ],
        work,
    )  # fmt: skip
    assert code == 0, out
    dataset = Dataset.load(work / "campaign.npz")
    assert dataset.arm_config == NEW_ARM.record()
    assert len(dataset) >= FRAMES - 5 and dataset.valid.mean() > 0.8
    # The tip, measured through a Y-up millimetre mocap, is where this arm reaches.
    reach = np.linalg.norm(dataset.tip_position_m[dataset.valid], axis=1)
    assert reach.min() > 0.12 and reach.max() < 0.245  # the packaged arm is 0.30 m long
    code, out = run(
        [
            "softarm_train", "campaign.npz", "-o", "models/arm.npz", "--epochs", "3",
            "--min-train-windows", "32", "--min-val-windows", "8", "--quiet",
            "--arm", "my_arm.yaml",
        ],
        work,
        timeout=180,
    )  # fmt: skip
    assert code == 0, out
    model = runtime.load(work / "models/arm.npz")
    assert model.arm_config == NEW_ARM.record()

    # Step 6: tracking on this arm accepts the model ... (the valves start enabled here:
    # ten steps take two seconds, less than a person needs to enable them).
    tracking = edited("real_arm_tracking", work, modbus, vrpn)
    common = ["--quiet", "--set", f"ik_controller.period_s={PERIOD_S}"]
    code, out = run(
        [
            "bringup", str(tracking), *common, "--log-dir", str(work / "log/tracking"),
            "--set", "ik_controller.n_steps=10", "--set", "ik_controller.lead_in_steps=1",
            "--set", "valve_bridge.start_enabled=true",
        ],
        work,
        timeout=120,
    )  # fmt: skip
    assert code == 0, out
    controller_log = (work / "log/tracking/ik_controller.log").read_text()
    assert "trained on arm 'rehearsal-0142'" in controller_log
    (run_,) = read_tracking(work / "bags/tracking", period_s=PERIOD_S)
    assert len(run_.time_s) == 10 and np.isfinite(run_.errors_mm).sum() >= 8

    # ... and the packaged arm refuses it, naming both arms and what differs.
    code, out = run(
        [
            "bringup", str(tracking), *common, "--arm", "arm", "--log-dir",
            str(work / "log/refused"), "--set", "recorder.name=refused",
        ],
        work,
        timeout=120,
    )  # fmt: skip
    assert code == 2, out
    refused = (work / "log/refused/ik_controller.log").read_text()
    assert "ik_controller: error: model trained on arm 'rehearsal-0142'" in refused
    assert "but this arm is 'softarm-default'" in refused
    assert "segment_lengths_m [0.14, 0.1] vs [0.15, 0.15]" in refused
    assert hardware.alive()
