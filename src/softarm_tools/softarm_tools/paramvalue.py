"""Parameter values from YAML text, and parameters as ``ros2 param`` prints them.

``parameter_value("0.5", ParameterType.PARAMETER_DOUBLE)`` is the
``rcl_interfaces/msg/ParameterValue`` a ``SetParameters`` request carries: the
text is read as YAML, then made the parameter's declared type where that loses
nothing (an integer for a double parameter, any text for a string one), so
``softarm param set NODE gain 2`` works on a double ``gain``. No rclpy here.
"""

from __future__ import annotations

import math
from typing import Any

import yaml
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, ParameterValue

from softarm_common.errors import SoftarmError

T = ParameterType

#: Each parameter type's name (as ``ros2 param describe`` prints it) and value field.
TYPES: dict[int, tuple[str, str]] = {
    T.PARAMETER_NOT_SET: ("not set", ""),
    T.PARAMETER_BOOL: ("boolean", "bool_value"),
    T.PARAMETER_INTEGER: ("integer", "integer_value"),
    T.PARAMETER_DOUBLE: ("double", "double_value"),
    T.PARAMETER_STRING: ("string", "string_value"),
    T.PARAMETER_BYTE_ARRAY: ("byte array", "byte_array_value"),
    T.PARAMETER_BOOL_ARRAY: ("boolean array", "bool_array_value"),
    T.PARAMETER_INTEGER_ARRAY: ("integer array", "integer_array_value"),
    T.PARAMETER_DOUBLE_ARRAY: ("double array", "double_array_value"),
    T.PARAMETER_STRING_ARRAY: ("string array", "string_array_value"),
}
_INT64 = (-(2**63), 2**63 - 1)


class ParameterValueError(SoftarmError):
    """A value given for a parameter cannot be a value of it."""


def type_name(parameter_type: int) -> str:
    """The name of a ``ParameterType`` constant (``"double"``, ``"string array"``, ...)."""
    return TYPES.get(parameter_type, (f"unknown type {parameter_type}", ""))[0]


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return _is_int(value) or isinstance(value, float)


def _natural_type(value: Any) -> int:
    """The parameter type a YAML value reads as by itself (as ``ros2 param set`` does)."""
    if isinstance(value, bool):
        return T.PARAMETER_BOOL
    if _is_int(value):
        return T.PARAMETER_INTEGER
    if isinstance(value, float):
        return T.PARAMETER_DOUBLE
    if isinstance(value, str):
        return T.PARAMETER_STRING
    if isinstance(value, list) and value:
        if all(isinstance(v, bool) for v in value):
            return T.PARAMETER_BOOL_ARRAY
        if all(_is_int(v) for v in value):
            return T.PARAMETER_INTEGER_ARRAY
        if all(_is_number(v) for v in value):
            return T.PARAMETER_DOUBLE_ARRAY
        if all(isinstance(v, str) for v in value):
            return T.PARAMETER_STRING_ARRAY
        raise ParameterValueError(
            f"{value!r} mixes types: a parameter array holds only booleans, integers, "
            "numbers or strings"
        )
    if isinstance(value, list):
        raise ParameterValueError("an empty list has no type: give the parameter's type")
    raise ParameterValueError(
        f"{value!r} is not a parameter value (boolean, integer, double, string or a list of one)"
    )


def _coerce(value: Any, text: str, expected: int) -> Any | None:
    """``value`` as the ``expected`` type when that loses nothing, else None."""
    if expected == T.PARAMETER_DOUBLE and _is_number(value):
        return float(value)
    if expected == T.PARAMETER_STRING:
        return value if isinstance(value, str) else text.strip()
    if not isinstance(value, list):
        return None
    if expected == T.PARAMETER_DOUBLE_ARRAY and all(_is_number(v) for v in value):
        return [float(v) for v in value]
    if expected == T.PARAMETER_STRING_ARRAY and all(isinstance(v, str) for v in value):
        return list(value)
    if expected == T.PARAMETER_BYTE_ARRAY and all(_is_int(v) and 0 <= v <= 255 for v in value):
        return bytes(value)
    if expected in (T.PARAMETER_INTEGER_ARRAY, T.PARAMETER_BOOL_ARRAY) and not value:
        return []
    return None


def parameter_value(text: str, expected: int | None = None) -> ParameterValue:
    """The ``ParameterValue`` of YAML ``text``, of type ``expected`` when one is given.

    Without ``expected`` (or for a parameter that is not set), the value keeps
    the type YAML gives it. With it, a value that cannot be that type raises
    ``ParameterValueError`` naming both types.
    """
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        value = text
    if value is None and text.strip() in ("", "~", "null", "Null", "NULL"):
        raise ParameterValueError("no value given: a parameter cannot be set to nothing")
    natural = None
    if expected is None or expected == T.PARAMETER_NOT_SET:
        natural = _natural_type(value)
        parameter_type = natural
    else:
        parameter_type = expected
        coerced = _coerce(value, text, expected)
        if coerced is not None:
            value = coerced
        else:
            try:
                natural = _natural_type(value)
            except ParameterValueError:
                natural = None
            if natural != expected:
                what = type_name(natural) if natural is not None else "no parameter type"
                raise ParameterValueError(
                    f"{text!r} reads as {what}, but the parameter is {type_name(expected)}"
                )
    _check_range(value, parameter_type)
    result = ParameterValue(type=parameter_type)
    setattr(result, TYPES[parameter_type][1], value)
    return result


def _check_range(value: Any, parameter_type: int) -> None:
    items = value if isinstance(value, list) else [value]
    if parameter_type in (T.PARAMETER_INTEGER, T.PARAMETER_INTEGER_ARRAY):
        for item in items:
            if not _INT64[0] <= item <= _INT64[1]:
                raise ParameterValueError(f"{item} does not fit a 64-bit integer parameter")


def python_value(value: ParameterValue) -> Any:
    """The value a ``ParameterValue`` holds, as plain Python (None when not set)."""
    field = TYPES.get(value.type, ("", ""))[1]
    if not field:
        return None
    raw = getattr(value, field)
    if value.type == T.PARAMETER_BYTE_ARRAY:
        return [b if isinstance(b, int) else b[0] for b in raw]
    if hasattr(raw, "tolist"):
        return raw.tolist()
    return list(raw) if field.endswith("array_value") else raw


def value_text(value: ParameterValue) -> str:
    """The value in YAML flow style (``250.0``, ``[1, 2]``, ``"z_up"`` only when it must be)."""
    python = python_value(value)
    if isinstance(python, float) and not math.isfinite(python):
        return ".nan" if math.isnan(python) else (".inf" if python > 0 else "-.inf")
    if isinstance(python, float):
        return repr(python)
    text = yaml.safe_dump(python, default_flow_style=True, width=1 << 20)
    return text.removesuffix("...\n").strip()


def format_get(value: ParameterValue) -> str:
    """One line as ``ros2 param get`` prints it: ``Double value is: 250.0``."""
    if value.type == T.PARAMETER_NOT_SET:
        return "Parameter not set."
    name = type_name(value.type)
    if name.endswith(" array"):
        return f"{name[: -len(' array')].capitalize()} values are: {value_text(value)}"
    return f"{name.capitalize()} value is: {value_text(value)}"


def format_describe(descriptor: ParameterDescriptor) -> str:
    """The lines ``ros2 param describe`` prints: name, type, description, constraints."""
    lines = [f"Parameter name: {descriptor.name}", f"  Type: {type_name(descriptor.type)}"]
    if descriptor.description:
        lines.append(f"  Description: {descriptor.description}")
    lines.append("  Constraints:")
    lines.append(f"    Read only: {'true' if descriptor.read_only else 'false'}")
    if descriptor.dynamic_typing:
        lines.append("    Dynamic typing: true")
    for ranges in (descriptor.integer_range, descriptor.floating_point_range):
        for limits in ranges:
            lines.append(f"    Min value: {limits.from_value}")
            lines.append(f"    Max value: {limits.to_value}")
            if limits.step:
                lines.append(f"    Step: {limits.step}")
    if descriptor.additional_constraints:
        lines.append(f"    Additional constraints: {descriptor.additional_constraints}")
    return "\n".join(lines) + "\n"
