"""Declaring a parameter with its description and range in one call.

Every softarm parameter is declared through ``declare`` so that
``ros2 param describe`` shows what it means, its unit and its range, and so
that an out-of-range value fails at start-up with the parameter's name.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node

from softarm_common.errors import ConfigError

T = TypeVar("T")


def declare(
    node: Node,
    name: str,
    default: T,
    description: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    choices: Sequence[str] | None = None,
    read_only: bool = True,
) -> T:
    """Declare ``name`` on ``node`` and return its value.

    ``lo`` and ``hi`` give an inclusive range for a number (both or neither);
    ``choices`` the allowed values of a string. Raises ``ConfigError`` naming
    the parameter when the value given at start-up is out of range.
    """
    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if (lo is None) != (hi is None):
        raise ValueError(f"parameter {name!r}: give both lo and hi, or neither")
    if lo is not None and hi is not None:
        if isinstance(default, bool) or not isinstance(default, (int, float)):
            raise ValueError(f"parameter {name!r}: a range needs a number default")
        if isinstance(default, int):
            descriptor.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)
            ]
        descriptor.additional_constraints = f"{lo} to {hi}"
    if choices is not None:
        descriptor.additional_constraints = "one of: " + ", ".join(choices)
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except InvalidParameterValueException as error:
        raise ConfigError(
            f"parameter {name!r}: {error}; allowed: {descriptor.additional_constraints}"
        ) from None
    if choices is not None and value not in choices:
        raise ConfigError(f"parameter {name!r} is {value!r}; allowed: {', '.join(choices)}")
    return _as_python(value)


def _as_python(value: Any) -> Any:
    """Array parameters come back as array.array; callers want lists."""
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return value.tolist()
    return value
