"""Parameters are what the user wrote: misspelt names and wrong types are one line, exit 2."""

from __future__ import annotations

from collections.abc import Iterator
from typing import ClassVar

import pytest
import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from softarm_common.errors import ConfigError
from softarm_common.ros import run_node
from softarm_common.ros.params import declare, refuse_undeclared


@pytest.fixture
def make_node() -> Iterator:
    """A node in its own context, started with the given ``--ros-args`` parameters."""
    made: list[tuple[Context, Node]] = []

    def make(*params: str) -> Node:
        context = Context()
        args = ["test", "--ros-args", *[a for p in params for a in ("-p", p)]]
        rclpy.init(args=args, context=context)
        node = Node("limits", context=context)
        made.append((context, node))
        return node

    yield make
    for context, node in made:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_an_integer_given_for_a_float_is_that_float(make_node) -> None:
    node = make_node("max_pressure_kpa:=100", "gains_kpa:=[1, 2]")
    value = declare(node, "max_pressure_kpa", 250.0, "limit", lo=0.0, hi=250.0)
    gains = declare(node, "gains_kpa", [0.0, 0.0], "per channel")
    assert value == 100.0 and isinstance(value, float)
    assert gains == [1.0, 2.0] and all(isinstance(g, float) for g in gains)
    assert node.get_parameter("max_pressure_kpa").type_ == Parameter.Type.DOUBLE


def test_a_wrong_type_names_the_parameter_the_type_and_the_value(make_node) -> None:
    node = make_node("port:=abc")
    with pytest.raises(ConfigError, match=r"'port' is a string 'abc'; expected an integer"):
        declare(node, "port", 502, "Modbus TCP port", lo=1, hi=65535)


def test_a_float_given_for_an_integer_is_refused(make_node) -> None:
    node = make_node("port:=502.5")
    with pytest.raises(ConfigError, match="expected an integer"):
        declare(node, "port", 502, "Modbus TCP port", lo=1, hi=65535)


def test_a_misspelt_parameter_is_refused_with_the_close_match(make_node) -> None:
    node = make_node("max_presure_kpa:=50.0")
    declare(node, "max_pressure_kpa", 250.0, "limit", lo=0.0, hi=250.0)
    with pytest.raises(ConfigError, match=r"no parameter 'max_presure_kpa' \(did you mean "):
        refuse_undeclared(node)


def test_declared_overrides_and_rclpy_own_parameters_pass(make_node) -> None:
    node = make_node("max_pressure_kpa:=50.0", "use_sim_time:=true")
    declare(node, "max_pressure_kpa", 250.0, "limit", lo=0.0, hi=250.0)
    refuse_undeclared(node)


def refused_recorder_log(launch, tmp_path, **params) -> str:
    """Start the recorder with ``params``; it must exit 2 with a one-line error, no bag."""
    recorder = launch.node(
        "softarm_bag", "recorder", params={"output_dir": str(tmp_path), **params}
    )
    assert recorder.wait(30) == 2
    log = recorder.log()
    assert "Traceback" not in log
    assert not list(tmp_path.iterdir()), "a refused recorder opened a bag"
    return log


def test_a_node_process_refuses_a_misspelt_limit(launch, tmp_path) -> None:
    log = refused_recorder_log(launch, tmp_path, max_presure_kpa=50.0)
    assert "no parameter 'max_presure_kpa'" in log


def test_a_node_process_reports_a_wrong_type_in_one_line(launch, tmp_path) -> None:
    log = refused_recorder_log(launch, tmp_path, discovery_period_s="soon")
    assert "'discovery_period_s' is a string 'soon'; expected a float" in log


def test_a_node_refuses_an_executor_it_cannot_run_under(launch, tmp_path) -> None:
    # rclpy's EventsExecutor cannot call the recorder's callbacks (they take the info).
    log = refused_recorder_log(launch, tmp_path, executor="events")
    assert "parameter 'executor' is 'events'; allowed: single, multi" in log


class Effects(Node):
    """A node that notes when ``run_node`` starts and closes it, and ends at once."""

    calls: ClassVar[list[str]] = []

    def __init__(self) -> None:
        super().__init__("effects")
        declare(self, "limit_kpa", 100.0, "a limit", lo=0.0, hi=250.0)
        self.finished = False

    def start(self) -> None:
        Effects.calls.append("start")
        self.finished = True  # the loop ends on its first look

    def close(self) -> None:
        Effects.calls.append("close")


class EffectsInConstructor(Effects):
    """The same node without ``start()``: its constructor is where it starts."""

    start = None  # type: ignore[assignment]


@pytest.fixture
def calls() -> Iterator[list[str]]:
    Effects.calls = []
    yield Effects.calls


def test_a_refused_node_is_neither_started_nor_closed(calls) -> None:
    # A task node closed after a refusal would stop the controller and vent the arm.
    code = run_node(Effects, ["effects", "--ros-args", "-p", "limit_kp:=50.0"])
    assert code == 2
    assert calls == []


def test_a_node_whose_parameters_pass_is_started_then_closed(calls) -> None:
    assert run_node(Effects, ["effects", "--ros-args", "-p", "limit_kpa:=50.0"]) == 0
    assert calls == ["start", "close"]


def test_a_node_without_start_is_closed_even_when_refused(calls) -> None:
    # What it opened in its constructor must still be released.
    code = run_node(EffectsInConstructor, ["effects", "--ros-args", "-p", "executor:=fast"])
    assert code == 2
    assert calls == ["close"]
