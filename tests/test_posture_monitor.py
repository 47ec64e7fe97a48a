"""The ik_controller watches the forearm's posture: a tilted base holds or vents the run."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from campaignbag import campaign_bag
from harness import MessageQueue, Probe
from softarm_common.geometry import quat_from_rotation_vector, quat_multiply
from softarm_common.ros import STATE_QOS
from softarm_ik.control import runtime
from softarm_ik.control.posture import BaseReference, angle_between_deg
from softarm_ik.data.dataset import Dataset, from_bags, from_simulation
from softarm_msgs.msg import ControllerState, ValveState

NS = "/softarm"
POSTURE_STATUS = f"{NS}/ik_controller/posture"
#: The simulated arm's base in world (sim_arm.yaml), and a few degrees about it.
SIM_BASE = np.array([0.5, 0.5, 0.5, 0.5])


def wobble(degrees: list[float]) -> np.ndarray:
    """The sim's base turned by each of ``degrees`` about its x axis (one per frame)."""
    turns = quat_from_rotation_vector(np.radians(degrees)[:, None] * [1.0, 0.0, 0.0])
    return quat_multiply(SIM_BASE, turns)


def test_campaign_bags_give_the_mean_base_orientation_or_say_none(tmp_path: Path) -> None:
    with_base = campaign_bag(tmp_path / "a", base_xyzw=wobble([-4, -2, 0, 2, 4, 0, 0, 0]))
    shifted = campaign_bag(tmp_path / "b", base_xyzw=-wobble([6] * 8))  # -q: the same
    without = campaign_bag(tmp_path / "c")
    one = from_bags([with_base])
    assert angle_between_deg(np.array(one.base_reference.quaternion_xyzw), SIM_BASE) < 1e-6
    assert one.base_reference.samples == 8
    assert "base orientation: tilt 90.0 deg, mean of 8 samples" in one.summary()
    both = from_bags([with_base, shifted, without])
    mean = np.array(both.base_reference.quaternion_xyzw)
    assert angle_between_deg(mean, SIM_BASE) == pytest.approx(3.0, abs=0.05)
    assert both.base_reference.samples == 16
    saved = Dataset.load(both.save(tmp_path / "both.npz"))
    assert saved.base_reference == both.base_reference
    joined = Dataset.concat([one, saved])
    assert joined.base_reference.samples == 24
    none = from_bags([without])
    assert none.base_reference is None
    assert "base orientation: none recorded (no bodies/arm_base)" in none.summary()


def test_training_keeps_the_reference_in_the_model_file(tmp_path: Path) -> None:
    import torch

    from softarm_ik.learn import train

    torch.set_num_threads(1)
    dataset = from_simulation(None, 300, seed=3)
    reference = BaseReference.from_samples(wobble([20.0]))
    dataset.provenance["base_orientation"] = reference.to_meta()
    config = train.TrainConfig(epochs=1, min_train_windows=16, min_val_windows=4)
    lines: list[str] = []
    trained = train.train([dataset], ["sim"], config, dataset.arm_config, log=lines.append)
    model = runtime.load(train.save(trained, tmp_path / "model.npz"))
    assert model.meta["base_orientation"]["samples"] == 1
    got = np.array(model.base_reference.quaternion_xyzw)
    assert angle_between_deg(got, SIM_BASE) == pytest.approx(20.0)
    assert any("posture reference: base tilt" in line for line in lines)


def start(launch, probe: Probe, model_file: Path, action: str) -> tuple[Any, MessageQueue]:
    """Fake hardware in lock-step topics mode and a controller running a long path.

    Returns the controller and the ``/diagnostics`` the probe hears from the start.
    """
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
    launch.node(
        "softarm_sim",
        "fake_hardware",
        params={"interface": "topics", "lockstep": True, "pose_reliable": True},
        namespace=NS,
    )
    controller = launch.node(
        "softarm_ik",
        "ik_controller",
        params={
            "use_sim_time": True,
            "model": str(model_file),
            "trajectory": "circle",
            "n_steps": 40,
            "loops": 1000,  # runs until the posture ends it
            "lead_in_steps": 0,
            "posture_warn_deg": 10.0,
            "posture_limit_deg": 20.0,
            "posture_action": action,
        },
        namespace=NS,
    )
    return controller, diagnostics


def posture(queue: MessageQueue, level: bytes, text: str = "") -> dict[str, str]:
    """Wait for the controller's posture status at ``level`` saying ``text``.

    Returns its message and values.
    """

    def ours(status: DiagnosticStatus) -> bool:
        return status.name == POSTURE_STATUS and status.level == level and text in status.message

    array = queue.wait(lambda a: any(ours(s) for s in a.status), 20.0)
    status = next(s for s in array.status if ours(s))
    return {"message": status.message, **{kv.key: kv.value for kv in status.values}}


def tilt(probe: Probe, degrees: float) -> None:
    """Tilt the simulated forearm while the run goes on (the fake hardware's parameter)."""
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=degrees)
    request = SetParameters.Request(parameters=[ParameterMsg(name="base_tilt_deg", value=value)])
    reply = probe.call(SetParameters, f"{NS}/fake_hardware/set_parameters", request)
    assert reply.results[0].successful, reply.results[0].reason


def test_beyond_the_limit_vent_calls_vent_and_ends_the_run(
    launch, probe: Probe, model_file: Path
) -> None:
    valves = probe.subscribe(ValveState, f"{NS}/valve_state", STATE_QOS)
    controller, diagnostics = start(launch, probe, model_file, "vent")
    # The test model has no campaign reference: the start of the run is it, said at WARN.
    controller.wait_for_log("judged against the base's orientation at the start of this run")
    ok = posture(diagnostics, DiagnosticStatus.OK)
    assert float(ok["posture_angle_deg"]) < 0.5
    assert float(ok["base_tilt_deg"]) == 90.0  # the simulated forearm is horizontal
    tilt(probe, 30.0)
    error = posture(diagnostics, DiagnosticStatus.ERROR, "vented, run ended")
    assert abs(float(error["posture_angle_deg"]) - 30.0) < 0.1
    assert "30.0 deg from the reference, beyond posture_limit_deg 20.0" in error["message"]
    assert controller.wait(20) == 2
    log = controller.log()
    assert "30.0 deg from the reference" in log and "venting and ending the run" in log
    assert "(vent service: vented" in log  # the valves answered
    valves.wait(lambda m: not m.enabled and m.status == ValveState.VENTED_COMMAND, 10)


def test_beyond_the_limit_hold_stops_commands_until_back_below_the_warning(
    launch, probe: Probe, model_file: Path
) -> None:
    states = probe.subscribe(ControllerState, f"{NS}/controller_state", STATE_QOS)
    controller, diagnostics = start(launch, probe, model_file, "hold")
    states.wait_for(count=3)
    tilt(probe, 15.0)  # beyond the warning only: the run goes on
    warning = posture(diagnostics, DiagnosticStatus.WARN, "beyond warning")
    assert abs(float(warning["posture_angle_deg"]) - 15.0) < 0.1
    controller.wait_for_log("beyond the warning 10.0 deg")
    going = len(states.messages)
    states.wait_for(count=going + 3)
    tilt(probe, 25.0)
    held = posture(diagnostics, DiagnosticStatus.ERROR, "(hold)")
    assert abs(float(held["posture_angle_deg"]) - 25.0) < 0.1
    diagnostics.clear()
    posture(diagnostics, DiagnosticStatus.ERROR)
    stopped = len(states.messages)
    posture(diagnostics, DiagnosticStatus.ERROR)  # a second later: still no new step
    assert len(states.messages) == stopped
    tilt(probe, 12.0)  # below the limit, above the warning: still held
    posture(diagnostics, DiagnosticStatus.WARN, "commands held until it is back below")
    diagnostics.clear()
    posture(diagnostics, DiagnosticStatus.WARN, "beyond warning")
    assert len(states.messages) == stopped
    tilt(probe, 3.0)  # back: the held step goes out, the run goes on
    states.wait_for(count=stopped + 3)
    assert controller.alive()
    controller.wait_for_log("forearm posture back")


def test_malformed_poses_are_dropped_said_and_counted(
    launch, probe: Probe, model_file: Path
) -> None:
    # Both pose topics are read from their bytes: bytes too short for a pose are dropped
    # with an ERROR naming the topic, counted on /diagnostics, and the run goes on.
    from geometry_msgs.msg import PoseStamped

    from softarm_common.ros import POSE_QOS

    states = probe.subscribe(ControllerState, f"{NS}/controller_state", STATE_QOS)
    controller, diagnostics = start(launch, probe, model_file, "hold")
    posture(diagnostics, DiagnosticStatus.OK)
    short = b"\x00\x01\x00\x00" + bytes(20)  # a header, then no pose
    for topic, said in (
        ("tip_pose", "tip_pose dropped ("),
        ("bodies/arm_base", "base pose dropped ("),
    ):
        publisher = probe.publisher(PoseStamped, f"{NS}/{topic}", POSE_QOS)
        probe.wait_for_subscribers(publisher)  # the controller
        deadline = time.monotonic() + 20
        # Best effort: the first message after matching may not arrive; send until said.
        while said not in controller.log() and time.monotonic() < deadline:
            publisher.publish(short)
            time.sleep(0.1)
        assert said in controller.log(), controller.log()
        line = next(line for line in controller.log().splitlines() if said in line)
        assert "[ERROR]" in line and "malformed so far" in line and "too short" in line

    def counted(array: DiagnosticArray) -> bool:
        return any(
            kv.key == "malformed poses" and int(kv.value) >= 2
            for status in array.status
            for kv in status.values
        )

    diagnostics.wait(counted, 20.0)
    going = len(states.messages)
    states.wait_for(count=going + 2)
    assert controller.alive()
