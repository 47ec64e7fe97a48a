"""The ik_controller node: refuses a foreign model, keeps the cadence, falls back safely."""

from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import numpy as np
import yaml
from geometry_msgs.msg import PoseStamped
from rosgraph_msgs.msg import Clock

from harness import Probe
from softarm_common.arm import ArmDescription
from softarm_common.ros import COMMAND_QOS, STATE_QOS, to_stamp
from softarm_msgs.msg import ControllerState, PressureCommand, ValveState

SEC = 1_000_000_000


def test_a_model_of_another_arm_is_refused(launch, model_file: Path, tmp_path: Path) -> None:
    other = tmp_path / "other_arm.yaml"
    longer = ArmDescription.default().replace(segment_lengths_m=(0.15, 0.18))
    other.write_text(yaml.safe_dump(longer.to_dict()))
    old = tmp_path / "old_arm.yaml"
    old.write_text("segment_length_m: 0.18\n")
    for arm, message in [
        (other, "but this arm is 'softarm-default' ("),
        (other, "differ in segment_lengths_m [0.15, 0.15] vs [0.15, 0.18]"),
        (old, f"softarm_arm convert {old}"),
    ]:
        node = launch.node(
            "softarm_ik",
            "ik_controller",
            params={"model": str(model_file), "arm": str(arm), "trajectory": "circle"},
            namespace="/softarm",
        )
        assert node.wait(30) == 2
        assert message in node.log()


def test_runs_a_trajectory_in_lock_step_and_exits(launch, probe: Probe, model_file: Path) -> None:
    states = probe.subscribe(ControllerState, "/softarm/controller_state", STATE_QOS)
    commands = probe.subscribe(PressureCommand, "/softarm/pressure_command", COMMAND_QOS)
    # Like a recorder, the probe listens to the whole run; the controller waits for it.
    probe.subscribe(PoseStamped, "/softarm/tip_pose", STATE_QOS)
    probe.subscribe(ValveState, "/softarm/valve_state", STATE_QOS)
    launch.node(
        "softarm_sim",
        "fake_hardware",
        params={"interface": "topics", "lockstep": True, "pose_reliable": True},
        namespace="/softarm",
    )
    controller = launch.node(
        "softarm_ik",
        "ik_controller",
        params={
            "use_sim_time": True,
            "model": str(model_file),
            "trajectory": "star",
            "n_steps": 6,
            "lead_in_steps": 1,
            "max_pressure_kpa": 180.0,
            "pose_reliable": True,
            "wait_for_recorder": True,
        },
        namespace="/softarm",
    )
    assert controller.wait(60) == 0  # finished the path by itself
    got = states.wait_for(count=7, timeout=5)
    assert [s.step for s in got] == list(range(7))
    assert [s.trajectory for s in got] == ["lead_in"] + ["star"] * 6
    stamps = np.array([s.header.stamp.sec * SEC + s.header.stamp.nanosec for s in got])
    assert np.all(np.diff(stamps) == 3 * SEC)  # one command every period of sim time
    pressures = np.array([list(c.pressure_kpa) for c in commands.wait_for(count=7)])
    assert pressures.min() >= 0.0 and pressures.max() <= 180.0
    assert not any(s.closed_loop for s in got)
    assert {s.mode for s in got} == {"open"}
    # The mocap saw the arm: the measured tip is reported each step after the first.
    assert all(math.isfinite(s.measured.x) for s in got[1:])
    assert "trajectory star done: 7 steps" in controller.log()


def test_closed_loop_without_mocap_falls_back_to_open_loop(
    launch, probe: Probe, model_file: Path
) -> None:
    states = probe.subscribe(ControllerState, "/softarm/controller_state", STATE_QOS)
    probe.subscribe(PressureCommand, "/softarm/pressure_command", COMMAND_QOS)  # the "valves"
    clock = probe.publisher(Clock, "/clock", 10)
    controller = launch.node(
        "softarm_ik",
        "ik_controller",
        params={
            "use_sim_time": True,
            "model": str(model_file),
            "trajectory": "circle",
            "n_steps": 4,
            "lead_in_steps": 0,
            "closed_loop": True,
            # The opt-in guards reach the controller (and stay idle without a measurement).
            "move_gain_max": 3.0,
            "span_radius_kpa": 60.0,
        },
        namespace="/softarm",
    )
    # The probe plays the clock (half a second every 20 ms) until four steps are out.
    now, deadline = 1 * SEC, time.monotonic() + 30
    while len(states.messages) < 4 and controller.alive() and time.monotonic() < deadline:
        clock.publish(Clock(clock=to_stamp(now)))
        now += SEC // 2
        time.sleep(0.02)
    got = states.wait_for(count=4, timeout=5)
    assert not any(s.closed_loop for s in got)
    assert {s.mode for s in got} == {"closed"}  # still a closed-loop run: scored as one
    assert all(math.isnan(s.measured.x) for s in got)
    controller.wait_for_log("closed loop falls back to open loop")
    # The clock holds: the last period never ends, and Ctrl-C interrupts the run.
    assert controller.stop(signal.SIGINT, timeout=10) == 130
    assert "trajectory circle interrupted after 4 of 4 steps" in controller.log()
