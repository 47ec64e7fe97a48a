"""Messages printed as YAML, as topic echo shows them."""

import math

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from softarm_msgs.msg import PressureCommand
from softarm_tools.yamlfmt import message_to_yaml


def test_nested_message_and_fixed_array_round_trip_through_yaml() -> None:
    command = PressureCommand()
    command.header.frame_id = "softarm_base"
    command.header.stamp.sec = 12
    command.pressure_kpa = [0.0, 12.5, 250.0, 1e-3, math.pi, 99.0]
    text = message_to_yaml(command)
    assert text.startswith(
        "header:\n  stamp:\n    sec: 12\n    nanosec: 0\n  frame_id: softarm_base\n"
    )
    parsed = yaml.safe_load(text)
    assert parsed["pressure_kpa"] == [0.0, 12.5, 250.0, 1e-3, math.pi, 99.0]


def test_sequences_of_messages_strings_needing_quotes_nan_and_empty() -> None:
    status = DiagnosticStatus(name="a: b", message="", hardware_id="true", level=b"\x02")
    status.values = [KeyValue(key="k", value="v1"), KeyValue(key="n", value="3")]
    array = DiagnosticArray(status=[status])
    parsed = yaml.safe_load(message_to_yaml(array))
    (got,) = parsed["status"]
    assert got["name"] == "a: b" and got["message"] == "" and got["hardware_id"] == "true"
    assert got["level"] == 2
    assert got["values"] == [{"key": "k", "value": "v1"}, {"key": "n", "value": "3"}]
    nan = PressureCommand(pressure_kpa=[math.nan] * 6)
    assert all(math.isnan(v) for v in yaml.safe_load(message_to_yaml(nan))["pressure_kpa"])
    assert "status: []" in message_to_yaml(DiagnosticArray())
