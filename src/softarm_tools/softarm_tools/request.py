"""Service types by name, and a request's fields from YAML, as ``ros2 service call`` takes them.

``fill(message, "{data: true}")`` sets the fields named in the YAML mapping
(nested messages as nested mappings, arrays as lists) and leaves the others at
their defaults; a wrong name, type or length is a ``RequestError`` naming the
field. The generated message classes check nothing themselves (field checks
are off by default in Jazzy), so every value is checked here before it can
reach the serializer. No rclpy in this module.
"""

from __future__ import annotations

import importlib
import math
import re
from typing import Any

import yaml

from softarm_common.errors import SoftarmError
from softarm_common.msgtypes import MessageTypeError, message_class, split_type

_INT_RANGES = {
    "int8": (-(2**7), 2**7 - 1),
    "uint8": (0, 2**8 - 1),
    "int16": (-(2**15), 2**15 - 1),
    "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint32": (0, 2**32 - 1),
    "int64": (-(2**63), 2**63 - 1),
    "uint64": (0, 2**64 - 1),
}
_FLOATS = frozenset({"float", "double", "long double"})
_ARRAY = re.compile(r"^(?P<item>.+)\[(?P<size>\d+)\]$")
_SEQUENCE = re.compile(r"^sequence<(?P<item>.+?)(?:, (?P<bound>\d+))?>$")
_BOUNDED_STRING = re.compile(r"^w?string<=(?P<bound>\d+)$")


class RequestError(SoftarmError):
    """A request (or other message) cannot be built from the YAML given."""


def service_class(type_name: str) -> type:
    """Import and return the service class of ``pkg/srv/Type``; raise naming what is wrong."""
    package, kind, name = split_type(type_name)
    if kind != "srv":
        raise MessageTypeError(f"{type_name!r} is not a service type name like 'pkg/srv/Type'")
    try:
        module = importlib.import_module(f"{package}.srv")
    except ImportError as error:
        raise MessageTypeError(
            f"service type {type_name}: its Python package {package!r} is not installed ({error})"
        ) from None
    cls = getattr(module, name, None)
    if cls is None or not hasattr(cls, "Request") or not hasattr(cls, "Response"):
        raise MessageTypeError(
            f"service type {type_name}: package {package!r} has no srv {name!r}"
        )
    return cls


def parse_yaml_mapping(text: str | None, what: str = "request") -> dict[str, Any]:
    """The YAML mapping in ``text`` (empty or None: no fields); a ``RequestError`` otherwise."""
    if text is None or not text.strip():
        return {}
    try:
        values = yaml.safe_load(text)
    except yaml.YAMLError as error:
        problem = str(error).replace("\n", " ")
        raise RequestError(f"{what} {text!r} is not valid YAML: {problem}") from None
    if values is None:
        return {}
    if not isinstance(values, dict):
        raise RequestError(
            f"{what} {text!r} is not a YAML mapping of field names to values, "
            'e.g. "{data: true}"'
        )
    return values


def fill(message: Any, text: str | dict[str, Any] | None) -> Any:
    """Set ``message``'s fields from a YAML mapping (text or already parsed); return it."""
    values = text if isinstance(text, dict) else parse_yaml_mapping(text)
    _set_fields(message, values, "")
    return message


def _set_fields(message: Any, values: dict[str, Any], prefix: str) -> None:
    fields = type(message).get_fields_and_field_types()
    for name, value in values.items():
        path = f"{prefix}{name}"
        if name not in fields:
            known = ", ".join(fields) or "none"
            raise RequestError(f"{type(message).__name__} has no field {path!r} (fields: {known})")
        current = getattr(message, name)
        setattr(message, name, _convert(fields[name], value, path, current))


def _convert(type_text: str, value: Any, path: str, current: Any = None) -> Any:
    """``value`` checked, and made the Python type a field of ``type_text`` takes."""
    array = _ARRAY.match(type_text)
    sequence = _SEQUENCE.match(type_text)
    if array or sequence:
        match = array or sequence
        assert match is not None
        item_type = match["item"]
        if not isinstance(value, list):
            raise RequestError(f"field {path}: expected a list for {type_text}, got {value!r}")
        if array and len(value) != int(array["size"]):
            raise RequestError(
                f"field {path}: {type_text} needs exactly {array['size']} values, got {len(value)}"
            )
        if sequence and sequence["bound"] and len(value) > int(sequence["bound"]):
            raise RequestError(
                f"field {path}: {type_text} takes at most {sequence['bound']} values, "
                f"got {len(value)}"
            )
        return [_convert(item_type, item, f"{path}[{i}]") for i, item in enumerate(value)]
    if "/" in type_text:
        if not isinstance(value, dict):
            raise RequestError(
                f"field {path}: expected a mapping for message {type_text}, got {value!r}"
            )
        nested = current if current is not None else _message_of(type_text)()
        _set_fields(nested, value, f"{path}.")
        return nested
    return _scalar(type_text, value, path)


def _message_of(type_text: str) -> type:
    package, name = type_text.split("/", 1)
    return message_class(f"{package}/msg/{name.rsplit('/', 1)[-1]}")


def _scalar(type_text: str, value: Any, path: str) -> Any:
    if type_text == "boolean":
        if not isinstance(value, bool):
            raise RequestError(f"field {path}: expected true or false, got {value!r}")
        return value
    if type_text in _INT_RANGES or type_text in ("octet", "byte"):
        lo, hi = _INT_RANGES.get(type_text, (0, 255))
        if isinstance(value, bool) or not isinstance(value, int):
            raise RequestError(f"field {path}: expected an integer ({type_text}), got {value!r}")
        if not lo <= value <= hi:
            raise RequestError(f"field {path}: {value} is outside {type_text}'s {lo}..{hi}")
        return bytes([value]) if type_text in ("octet", "byte") else value
    if type_text in _FLOATS:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise RequestError(f"field {path}: expected a number ({type_text}), got {value!r}")
        value = float(value)
        if type_text == "float" and math.isfinite(value) and abs(value) > 3.4028235e38:
            raise RequestError(f"field {path}: {value} does not fit a 32-bit float")
        return value
    if type_text == "char":
        if not (isinstance(value, str) and len(value) == 1):
            raise RequestError(f"field {path}: expected one character, got {value!r}")
        return value
    bounded = _BOUNDED_STRING.match(type_text)
    if type_text in ("string", "wstring") or bounded:
        if not isinstance(value, str):
            raise RequestError(
                f"field {path}: expected a string, got {value!r} (quote it: '\"{value}\"')"
            )
        if bounded and len(value) > int(bounded["bound"]):
            raise RequestError(f"field {path}: longer than {type_text}'s {bounded['bound']}")
        return value
    raise RequestError(f"field {path}: cannot set fields of type {type_text} from YAML")
