"""Node sets through the supervisor: the device path, and Ctrl-C on the wearable's bringup."""

from __future__ import annotations

import signal
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from diagnostic_msgs.msg import DiagnosticArray

from harness import ROOT, Probe, diag_values, wait_until
from softarm_bag import BagMetadata, read_messages, typestore
from softarm_bringup.track import TrackingJob, run_job
from softarm_ik.data.dataset import from_simulation
from softarm_ik.learn import train
from softarm_sim.valve_board import ValveBoard

BRINGUP = ROOT / "install/softarm_bringup/lib/softarm_bringup/bringup"


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An f+c model of the default simulated arm, small but good enough to track."""
    torch.set_num_threads(1)
    dataset = from_simulation(None, 3000, seed=2)
    config = train.TrainConfig(epochs=6, patience=3)
    trained = train.train([dataset], ["sim"], config, dataset.arm_config, log=lambda _m: None)
    return train.save(trained, tmp_path_factory.mktemp("model") / "model.npz")


def test_the_device_path_tracks_like_the_topic_path(model_file: Path, tmp_path: Path) -> None:
    """valve_bridge over Modbus and mocap_node over VRPN, unchanged, against fake devices."""
    common = {
        "model": model_file,
        "trajectory": "circle",
        "closed_loop": False,
        "n_steps": 12,
        "seed": 4,
        "timeout_s": 120,
    }
    topics = run_job(
        TrackingJob(**common, out_dir=tmp_path / "topics", config=Path("sim_tracking.yaml"))
    )
    devices = run_job(
        TrackingJob(
            **common, out_dir=tmp_path / "devices", config=Path("sim_devices_tracking.yaml")
        )
    )
    for run in (topics, devices):
        assert len(run.time_s) == 12 and run.missing <= 1
    # Same model, arm and targets: the errors agree within the noise of a free-running
    # clock, Modbus quantization (0.01 kPa) and mocap noise (0.1 mm apart, measured).
    # Pose stamps 0.5 s early once put 8 mm between them: each step's last pose already
    # answered the next command.
    assert abs(devices.summary()["mean_mm"] - topics.summary()["mean_mm"]) < 2.0
    assert np.allclose(devices.target_m, topics.target_m, atol=1e-9)
    assert (tmp_path / "devices/track_circle_open.png").exists()


def test_ctrl_c_of_the_bringup_vents_the_valves_and_completes_the_bag(
    model_file: Path, tmp_path: Path, probe: Probe
) -> None:
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
    with ValveBoard() as board:
        config = tmp_path / "arm.yaml"
        config.write_text(
            yaml.safe_dump(
                {
                    "namespace": "/softarm",
                    "nodes": [
                        {
                            "package": "softarm_bag",
                            "executable": "recorder",
                            "ready": "recording into",
                            "parameters": {
                                "output_dir": str(tmp_path),
                                "name": "session",
                                "discovery_period_s": 0.2,
                                "diagnostics_period_s": 0.2,
                            },
                        },
                        {
                            "package": "softarm_driver",
                            "executable": "valve_bridge",
                            "ready": "valve bridge to",
                            "parameters": {
                                "host": "127.0.0.1",
                                "port": board.port,
                                "start_enabled": True,
                                "rate_hz": 50.0,
                            },
                        },
                        {
                            "package": "softarm_ik",
                            "executable": "ik_controller",
                            "ends_run": True,
                            "parameters": {
                                "model": str(model_file),
                                "trajectory": "figure8",
                                "n_steps": 1000,
                                "period_s": 0.2,
                            },
                        },
                    ],
                }
            )
        )
        bringup = subprocess.Popen(
            [str(BRINGUP), str(config), "--log-dir", str(tmp_path / "logs"), "--quiet"],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        try:
            # The supervisor waits for each node's ready line, not for the recorder to
            # discover the next node's topics: on a loaded machine that took longer than
            # the whole run. The shipped node sets gate the first command on it
            # (wait_for_recorder); this one has no mocap to gate on, so the test waits.
            diagnostics.wait(
                lambda a: int(diag_values(a).get("/softarm/valve_state messages", 0)) > 0,
                timeout=60,
            )
            # Five different setpoints: the bridge has run cycles since the first command
            # (each publishes a valve_state the recorder keeps), so the bag shows one
            # before the vent; stopping at the very first write raced that publish.
            seen: set[tuple[int, ...]] = set()

            def commands_applied() -> bool:
                counts = tuple(board.setpoint_counts())
                if any(counts):
                    seen.add(counts)
                return len(seen) >= 5

            wait_until(commands_applied, 60, "five setpoints at the board")
            assert board.enabled()
            bringup.send_signal(signal.SIGINT)  # what Ctrl-C in its terminal sends
            output = bringup.communicate(timeout=60)[0].decode()
        finally:
            if bringup.poll() is None:
                bringup.kill()
        # 130: Ctrl-C stopped the run before its trajectory (the ends_run node) was done.
        assert bringup.returncode == 130, output
        assert "'ik_controller': 130" in output
        # Vented: every setpoint zero and the enable coil off.
        assert board.setpoint_counts() == [0] * 6 and not board.enabled()
    # The bag is complete (metadata written at close) and ends with the vent.
    bag = tmp_path / "session"
    metadata = BagMetadata.read(bag)
    assert metadata.message_count == sum(1 for _ in read_messages(bag, strict=True))
    store = typestore("softarm_msgs/msg/ValveState")
    states = [
        store.deserialize_cdr(m.data, m.msgtype)
        for m in read_messages(bag, ["/softarm/valve_state"])
    ]
    assert any(max(s.commanded_kpa) > 0 for s in states)
    last = states[-1]
    assert not last.enabled and max(last.commanded_kpa) == 0.0
    assert "stopped" in output and "exit codes" in output
