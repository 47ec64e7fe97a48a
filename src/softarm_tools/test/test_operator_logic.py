"""The ROS-free parts of the operator commands: requests, parameter values, text, verdict."""

import io
import math

import pytest
from rcl_interfaces.msg import (
    FloatingPointRange,
    ParameterDescriptor,
    ParameterType,
    ParameterValue,
)
from rcl_interfaces.srv import GetParameters, SetParameters
from std_srvs.srv import SetBool

from softarm_common.msgtypes import MessageTypeError
from softarm_mocap.bodies import BodyTracker
from softarm_mocap.frames import WorldFrame
from softarm_mocap.vrpn import TrackerReport
from softarm_msgs.msg import ValveState
from softarm_tools.mocap_check import Collector, scale_verdict, summarize
from softarm_tools.paramvalue import (
    ParameterValueError,
    format_describe,
    format_get,
    parameter_value,
    python_value,
)
from softarm_tools.request import RequestError, fill, service_class
from softarm_tools.valvefmt import format_answer, format_valve_state, status_name

T = ParameterType


# --------------------------------------------------------------- requests


def test_service_types_by_name() -> None:
    assert service_class("std_srvs/srv/SetBool") is SetBool
    with pytest.raises(MessageTypeError, match="not a service type"):
        service_class("std_msgs/msg/String")
    with pytest.raises(MessageTypeError, match="has no srv 'Nope'"):
        service_class("std_srvs/srv/Nope")
    with pytest.raises(MessageTypeError, match="not installed"):
        service_class("no_such_pkg/srv/X")


def test_request_fields_from_yaml_nested_and_in_lists() -> None:
    assert fill(SetBool.Request(), "{data: true}").data is True
    assert fill(SetBool.Request(), None).data is False
    assert fill(SetBool.Request(), "").data is False
    request = fill(
        SetParameters.Request(),
        "{parameters: [{name: gain, value: {type: 3, double_value: 2}}]}",
    )
    assert request.parameters[0].name == "gain"
    assert request.parameters[0].value.double_value == 2.0
    assert isinstance(request.parameters[0].value.double_value, float)
    assert list(fill(GetParameters.Request(), "{names: [a, b]}").names) == ["a", "b"]
    state = fill(ValveState(), "{header: {frame_id: x}, commanded_kpa: [1, 2, 3, 4, 5, 6]}")
    assert state.header.frame_id == "x" and list(state.commanded_kpa) == [1, 2, 3, 4, 5, 6]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{data: 1}", "field data: expected true or false, got 1"),
        ("{date: true}", "has no field 'date' \\(fields: data\\)"),
        ("[true]", "not a YAML mapping"),
        ("{data: [", "not valid YAML"),
    ],
)
def test_a_bad_request_names_the_field(text: str, message: str) -> None:
    with pytest.raises(RequestError, match=message):
        fill(SetBool.Request(), text)


def test_types_lengths_and_ranges_are_checked() -> None:
    with pytest.raises(RequestError, match="exactly 6 values, got 2"):
        fill(ValveState(), "{measured_kpa: [1, 2]}")
    with pytest.raises(RequestError, match=r"256 is outside uint8's 0\.\.255"):
        fill(ValveState(), "{status: 256}")
    with pytest.raises(RequestError, match="expected a string"):
        fill(ValveState(), "{detail: 5}")
    with pytest.raises(RequestError, match=r"field header.stamp.sec: expected an integer"):
        fill(ValveState(), "{header: {stamp: {sec: 1.5}}}")
    with pytest.raises(RequestError, match=r"parameters\[0\]: expected a mapping"):
        fill(SetParameters.Request(), "{parameters: [3]}")


# --------------------------------------------------------------- parameter values


def test_values_keep_their_yaml_type_without_a_declared_type() -> None:
    assert parameter_value("true").type == T.PARAMETER_BOOL
    assert parameter_value("3").integer_value == 3
    assert parameter_value("2.5").double_value == 2.5
    assert parameter_value("z_up").string_value == "z_up"
    assert list(parameter_value("[1, 2]").integer_array_value) == [1, 2]
    assert list(parameter_value("[1, 2.5]").double_array_value) == [1.0, 2.5]
    assert list(parameter_value("[a, b]").string_array_value) == ["a", "b"]
    with pytest.raises(ParameterValueError, match="mixes types"):
        parameter_value("[1, a]")
    with pytest.raises(ParameterValueError, match="no value given"):
        parameter_value("")


def test_values_become_the_declared_type_when_nothing_is_lost() -> None:
    double = parameter_value("2", T.PARAMETER_DOUBLE)
    assert double.type == T.PARAMETER_DOUBLE and double.double_value == 2.0
    assert parameter_value("true", T.PARAMETER_STRING).string_value == "true"
    assert parameter_value("0.001", T.PARAMETER_STRING).string_value == "0.001"
    assert list(parameter_value("[1, 2]", T.PARAMETER_DOUBLE_ARRAY).double_array_value) == [
        1.0,
        2.0,
    ]
    assert parameter_value("[]", T.PARAMETER_INTEGER_ARRAY).type == T.PARAMETER_INTEGER_ARRAY
    with pytest.raises(ParameterValueError, match="reads as double, but the parameter is integer"):
        parameter_value("2.5", T.PARAMETER_INTEGER)
    with pytest.raises(ParameterValueError, match="reads as string, but the parameter is double"):
        parameter_value("abc", T.PARAMETER_DOUBLE)
    with pytest.raises(
        ParameterValueError, match="reads as integer, but the parameter is boolean"
    ):
        parameter_value("1", T.PARAMETER_BOOL)
    with pytest.raises(ParameterValueError, match="64-bit"):
        parameter_value(str(2**64), T.PARAMETER_INTEGER)


def test_values_print_as_ros2_param_get_prints_them() -> None:
    assert format_get(ParameterValue(type=T.PARAMETER_DOUBLE, double_value=250.0)) == (
        "Double value is: 250.0"
    )
    assert format_get(ParameterValue(type=T.PARAMETER_BOOL, bool_value=True)) == (
        "Boolean value is: true"
    )
    assert format_get(ParameterValue(type=T.PARAMETER_STRING, string_value="z_up")) == (
        "String value is: z_up"
    )
    assert format_get(parameter_value("[1, 2]")) == "Integer values are: [1, 2]"
    assert format_get(ParameterValue()) == "Parameter not set."
    assert python_value(parameter_value("[0.5, 1]")) == [0.5, 1.0]


def test_describe_shows_type_description_range_and_read_only() -> None:
    descriptor = ParameterDescriptor(
        name="max_pressure_kpa",
        type=T.PARAMETER_DOUBLE,
        description="Highest setpoint",
        read_only=True,
        additional_constraints="0.0 to 250.0",
        floating_point_range=[FloatingPointRange(from_value=0.0, to_value=250.0)],
    )
    assert format_describe(descriptor) == (
        "Parameter name: max_pressure_kpa\n"
        "  Type: double\n"
        "  Description: Highest setpoint\n"
        "  Constraints:\n"
        "    Read only: true\n"
        "    Min value: 0.0\n"
        "    Max value: 250.0\n"
        "    Additional constraints: 0.0 to 250.0\n"
    )


# --------------------------------------------------------------- valve text


def test_valve_state_for_a_person() -> None:
    state = ValveState(
        commanded_kpa=[10.0, 0, 0, 0, 0, 250.0],
        measured_kpa=[9.5, math.nan, 0, 0, 0, 249.0],
        enabled=True,
        status=ValveState.OK,
        detail="following",
    )
    text = format_valve_state(state)
    lines = text.splitlines()
    assert lines[0] == "valves ENABLED, status OK (following)"
    assert lines[2].split() == ["s1_a", "10.00", "9.50"]
    assert lines[3].split() == ["s1_b", "0.00", "-"]
    assert lines[7].split() == ["s2_c", "250.00", "249.00"]
    vented = format_valve_state(ValveState(status=ValveState.ESTOP))
    assert vented.startswith("valves vented (disabled), status ESTOP\n")
    assert status_name(ValveState.VENTED_WATCHDOG) == "VENTED_WATCHDOG"
    assert status_name(99) == "UNKNOWN(99)"
    assert format_answer("enable", False, "not connected") == "enable: REFUSED: not connected"


# --------------------------------------------------------------- mocap verdict


@pytest.mark.parametrize(
    ("distance_m", "scale", "ok", "text"),
    [
        (0.3, 1.0, True, "plausible: base-to-tip 0.300 m"),
        (0.3, 0.001, True, "with position_scale 0.001"),
        (300.0, 1.0, False, "positions look like millimetres: set position_scale: 0.001"),
        (0.0003, 0.001, False, "positions look like metres: set position_scale: 1 "),
        (30.0, 1.0, False, "positions look like centimetres: set position_scale: 0.01"),
        (1e6, 1.0, False, "not plausible for this arm"),
        (0.0, 1.0, False, "not plausible for this arm"),
    ],
)
def test_scale_verdict(distance_m: float, scale: float, ok: bool, text: str) -> None:
    verdict = scale_verdict(distance_m, scale)
    assert verdict.ok is ok
    assert text in verdict.text


def report(sender: str, position: tuple[float, float, float]) -> TrackerReport:
    return TrackerReport(sender, 0, position, (0.0, 0.0, 0.0, 1.0), 0.0, 0)


def test_summary_uses_the_node_frame_and_names_missing_bodies() -> None:
    frame = WorldFrame(0.001, "y")
    collector = Collector(BodyTracker(frame, "tip", "base"))
    for i in range(11):
        collector.on_report(report("base", (0.0, 1000.0, 0.0)), i * 10_000_000)
        collector.on_report(report("tip", (0.0, 1000.0, 300.0)), i * 10_000_000 + 1)
    out = io.StringIO()
    verdict = summarize(collector, 0.1, "base", "tip", out)
    assert verdict.ok, verdict.text
    text = out.getvalue()
    assert "base-to-tip base -> tip: 0.3000 m" in text
    # Y-up: server (0, 1000, 300) mm is world (0, -0.3, 1.0) m.
    tip_line = next(line for line in text.splitlines() if line.startswith("tip "))
    assert tip_line.split()[1:6] == ["11", "100.0", "0.0000", "-0.3000", "1.0000"]
    missing = summarize(collector, 0.1, "base", "wand", io.StringIO())
    assert not missing.ok and "no valid pose of 'wand'" in missing.text
