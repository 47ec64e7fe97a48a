"""Finding the Python class of a ROS message type from its name (``pkg/msg/Type``).

Importing a generated message module loads no rclpy; this module imports none.
"""

from __future__ import annotations

import importlib

from softarm_common.errors import SoftarmError


class MessageTypeError(SoftarmError, LookupError):
    """A message type's Python package is not installed, or the name is malformed."""


def split_type(type_name: str) -> tuple[str, str, str]:
    """``pkg/msg/Type`` (or ``pkg/Type``) as (package, interface kind, type)."""
    parts = type_name.strip().split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise MessageTypeError(f"{type_name!r} is not a message type name like 'pkg/msg/Type'")
    package, kind, name = parts
    return package, kind, name


def message_class(type_name: str, *, topic: str | None = None) -> type:
    """Import and return the class of ``type_name``; raises naming the type and the topic."""
    package, kind, name = split_type(type_name)
    on = f" (topic {topic})" if topic else ""
    try:
        module = importlib.import_module(f"{package}.{kind}")
    except ImportError as error:
        raise MessageTypeError(
            f"message type {type_name}{on}: its Python package {package!r} is not installed "
            f"({error}); build or install {package} and source its setup, "
            "or leave the topic out with --topics"
        ) from None
    cls = getattr(module, name, None)
    if cls is None or not hasattr(cls, "get_fields_and_field_types"):
        raise MessageTypeError(
            f"message type {type_name}{on}: package {package!r} is installed but has no "
            f"{kind} {name!r} (is the installed {package} older than the recording?)"
        )
    return cls
