"""The ik_controller watches the forearm's posture: a tilted base holds or vents the run."""

from __future__ import annotations

from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from harness import MessageQueue, Probe
from softarm_common.ros import STATE_QOS
from softarm_msgs.msg import ControllerState, ValveState

NS = "/softarm"
POSTURE_STATUS = f"{NS}/ik_controller/posture"


def start(launch, model_file: Path, action: str):
    """Fake hardware in lock-step topics mode and a controller running a long path."""
    launch.node(
        "softarm_sim",
        "fake_hardware",
        params={"interface": "topics", "lockstep": True, "pose_reliable": True},
        namespace=NS,
    )
    return launch.node(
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
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
    valves = probe.subscribe(ValveState, f"{NS}/valve_state", STATE_QOS)
    controller = start(launch, model_file, "vent")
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
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
    states = probe.subscribe(ControllerState, f"{NS}/controller_state", STATE_QOS)
    controller = start(launch, model_file, "hold")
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
