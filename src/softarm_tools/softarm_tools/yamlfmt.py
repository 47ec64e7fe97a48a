"""A ROS message as the YAML-like text ``ros2 topic echo`` prints.

Works on any generated ROS 2 Python message (anything with
``get_fields_and_field_types``), nested messages and arrays included.
No rclpy in this module.
"""

from __future__ import annotations

import json
import math
from typing import Any

import yaml


def _is_message(value: Any) -> bool:
    return hasattr(type(value), "get_fields_and_field_types")


def _scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return ".nan"
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        return repr(value)
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, bytes):
        return _string(value.decode("latin-1")) if len(value) != 1 else str(value[0])
    if hasattr(value, "item"):  # a numpy scalar
        return _scalar(value.item())
    return str(value)


def _string(text: str) -> str:
    """Plain when YAML would read it back as this same string, quoted otherwise."""
    try:
        plain = text != "" and "\n" not in text and yaml.safe_load(text) == text
    except yaml.YAMLError:
        plain = False
    return text if plain else json.dumps(text)


def _sequence(value: Any) -> list[Any] | None:
    if isinstance(value, (str, bytes)) or _is_message(value):
        return None
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        return value.tolist() if hasattr(value, "tolist") else list(value)
    return None


def _lines(message: Any, indent: str) -> list[str]:
    lines: list[str] = []
    for name in type(message).get_fields_and_field_types():
        value = getattr(message, name)
        lines.extend(_field(name, value, indent))
    return lines


def _field(name: str, value: Any, indent: str) -> list[str]:
    if _is_message(value):
        inner = _lines(value, indent + "  ")
        return [f"{indent}{name}:", *inner] if inner else [f"{indent}{name}: {{}}"]
    items = _sequence(value)
    if items is None:
        return [f"{indent}{name}: {_scalar(value)}"]
    if not items:
        return [f"{indent}{name}: []"]
    lines = [f"{indent}{name}:"]
    for item in items:
        if _is_message(item):
            inner = _lines(item, indent + "  ")
            if not inner:
                lines.append(f"{indent}- {{}}")
                continue
            lines.append(f"{indent}- {inner[0][len(indent) + 2 :]}")
            lines.extend(inner[1:])
        else:
            lines.append(f"{indent}- {_scalar(item)}")
    return lines


def message_to_yaml(message: Any) -> str:
    """The message's fields, one per line, nested messages indented by two spaces."""
    if not _is_message(message):
        raise TypeError(f"{type(message).__name__} is not a ROS message")
    return "\n".join(_lines(message, "")) + "\n"
