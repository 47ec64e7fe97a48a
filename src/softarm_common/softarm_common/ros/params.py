"""Declaring a parameter with its description and range in one call.

Every softarm parameter is declared through ``declare`` so that
``ros2 param describe`` shows what it means, its unit and its range, and so
that an out-of-range value fails at start-up with the parameter's name. A value
of the wrong type is one line too, except an integer given for a float, which is
taken as the float the user meant (``max_pressure_kpa: 100``). ``refuse_undeclared``
then rejects every override the node did not declare: a misspelt parameter must
never leave a limit at its default.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from typing import Any, TypeVar

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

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
    _take_int_as_float(node, name, default)
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except InvalidParameterTypeException:
        given = _override(node, name)
        raise ConfigError(
            f"parameter {name!r} is {_type_name(given)} {given!r}; expected {_type_name(default)}"
        ) from None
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


#: Parameters rclpy itself declares or interprets, which no softarm node lists.
_ROS_OWNED_PREFIXES = ("qos_overrides.",)


def refuse_undeclared(node: Node) -> None:
    """Raise ``ConfigError`` for any override (``-p``, params file) ``node`` did not declare.

    The message names the parameter and, when there is one, the declared name it is
    closest to, so ``max_presure_kpa`` points at ``max_pressure_kpa``.
    """
    declared = sorted(node.list_parameters([], 0).names)
    unknown = sorted(
        name
        for name in _overrides(node)
        if not node.has_parameter(name) and not name.startswith(_ROS_OWNED_PREFIXES)
    )
    if not unknown:
        return
    problems = []
    for name in unknown:
        close = difflib.get_close_matches(name, declared, n=1, cutoff=0.6)
        problems.append(f"{name!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
    raise ConfigError(
        f"node {node.get_name()!r} has no parameter {', '.join(problems)}; "
        f"its parameters: {', '.join(declared)}"
    )


def _overrides(node: Node) -> dict[str, Parameter]:
    # rclpy keeps the command line's and params files' values here and offers no
    # public accessor before a parameter is declared.
    return node._parameter_overrides


def _override(node: Node, name: str) -> Any:
    parameter = _overrides(node).get(name)
    return None if parameter is None else _as_python(parameter.value)


def _take_int_as_float(node: Node, name: str, default: Any) -> None:
    """Turn an integer override of a float parameter into that float, in place."""
    given = _override(node, name)
    if _is_float(default) and _is_int(given):
        _overrides(node)[name] = Parameter(name, value=float(given))
    elif (
        isinstance(default, (list, tuple))
        and default
        and all(_is_float(v) for v in default)
        and isinstance(given, list)
        and given
        and all(_is_int(v) or _is_float(v) for v in given)
    ):
        _overrides(node)[name] = Parameter(name, value=[float(v) for v in given])


def _is_float(value: Any) -> bool:
    return isinstance(value, float)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _type_name(value: Any) -> str:
    """A parameter type in the words of a YAML file."""
    if isinstance(value, Parameter.Type):
        return value.name.lower().replace("_", " ")
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a float"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        inner = _type_name(value[0]).split(" ", 1)[-1] if value else "value"
        return f"a list of {inner}s"
    return type(value).__name__
