"""``softarm param list | get | set | describe``: a running node's parameters.

Through the standard parameter services every rclpy and rclcpp node offers
(``NODE/list_parameters``, ``get_parameters``, ``set_parameters``,
``describe_parameters``); values and descriptors are read and printed by
``paramvalue``.
"""

from __future__ import annotations

import sys
from typing import Any, TextIO

from rcl_interfaces.msg import Parameter, ParameterDescriptor
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    ListParameters,
    SetParameters,
)

from softarm_common.errors import SoftarmError
from softarm_common.ros.command import CommandNode
from softarm_tools.paramvalue import (
    ParameterValueError,
    format_describe,
    format_get,
    parameter_value,
)
from softarm_tools.service import ServiceError, call


class ParameterError(SoftarmError):
    """The node has no such parameter, or refused the value."""


def node_name(node: str) -> str:
    """``valve_bridge`` or ``/softarm/valve_bridge`` as a fully qualified node name."""
    node = node.strip().rstrip("/")
    if not node:
        raise ParameterError("no node name given")
    return node if node.startswith("/") else "/" + node


def _call(
    ros: CommandNode, node: str, srv_type: type, service: str, request: Any, *, timeout_s: float
) -> Any:
    try:
        return call(ros, srv_type, f"{node}/{service}", request, timeout_s)
    except ServiceError as error:
        raise ParameterError(
            f"node {node}: no parameter service answered ({error}); "
            "is the node running ('softarm node list')?"
        ) from None


def _descriptor(ros: CommandNode, node: str, name: str, timeout_s: float) -> ParameterDescriptor:
    response = _call(
        ros,
        node,
        DescribeParameters,
        "describe_parameters",
        DescribeParameters.Request(names=[name]),
        timeout_s=timeout_s,
    )
    if not response.descriptors:
        raise ParameterError(
            f"node {node} has no parameter {name!r} ('softarm param list {node}' lists them)"
        )
    return response.descriptors[0]


def list_parameters(
    ros: CommandNode, node: str, timeout_s: float, out: TextIO = sys.stdout
) -> int:
    """Print the names of the node's parameters, sorted, one per line."""
    node = node_name(node)
    response = _call(
        ros,
        node,
        ListParameters,
        "list_parameters",
        ListParameters.Request(),
        timeout_s=timeout_s,
    )
    for name in sorted(response.result.names):
        print(name, file=out)
    return 0


def get_parameter(
    ros: CommandNode, node: str, name: str, timeout_s: float, out: TextIO = sys.stdout
) -> int:
    """Print one parameter's value as ``ros2 param get`` does (``Double value is: 1.0``)."""
    node = node_name(node)
    response = _call(
        ros,
        node,
        GetParameters,
        "get_parameters",
        GetParameters.Request(names=[name]),
        timeout_s=timeout_s,
    )
    if not response.values:
        raise ParameterError(
            f"node {node} has no parameter {name!r} ('softarm param list {node}' lists them)"
        )
    print(format_get(response.values[0]), file=out)
    return 0


def set_parameter(
    ros: CommandNode,
    node: str,
    name: str,
    value_text: str,
    timeout_s: float,
    *,
    out: TextIO = sys.stdout,
) -> int:
    """Set one parameter, the value read as YAML and made the parameter's declared type."""
    node = node_name(node)
    descriptor = _descriptor(ros, node, name, timeout_s)
    expected = None if descriptor.dynamic_typing else descriptor.type
    try:
        value = parameter_value(value_text, expected)
    except ParameterValueError as error:
        raise ParameterError(f"{node} {name}: {error}") from None
    request = SetParameters.Request(parameters=[Parameter(name=name, value=value)])
    response = _call(ros, node, SetParameters, "set_parameters", request, timeout_s=timeout_s)
    result = response.results[0] if response.results else None
    if result is None or not result.successful:
        reason = result.reason if result is not None else "no result returned"
        raise ParameterError(f"node {node} refused {name} = {value_text}: {reason}")
    print("Set parameter successful", file=out)
    return 0


def describe_parameter(
    ros: CommandNode, node: str, name: str, timeout_s: float, out: TextIO = sys.stdout
) -> int:
    """Print a parameter's type, description and constraints (range, read-only)."""
    node = node_name(node)
    out.write(format_describe(_descriptor(ros, node, name, timeout_s)))
    out.flush()
    return 0
