"""Message definitions and type hashes, as rosbag2 stores them in an MCAP schema.

The schema of a type is its ``.msg`` text followed, for every type it depends on
(depth first, each once), by a line of 80 ``=``, ``MSG: pkg/Type`` and that type's
text: what rosbag2's local message definition source writes. The ``.msg`` files are
looked up where ``ros2 run`` looks for packages (``AMENT_PREFIX_PATH``, then this
source tree for ``softarm_msgs``). The type hash (``RIHS01_...``) is the one rosidl
wrote into the type's ``.json`` beside its ``.msg``; rosbags computes it when there
is no ``.json``.
"""

from __future__ import annotations

import json
import os
import re
from functools import cache
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from softarm_bag.mcapscan import BagError

SEPARATOR = "=" * 80

_PRIMITIVES = frozenset(
    (
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
        "wstring",
        "time",
        "duration",
    )
)
_SOURCE_MSGS = Path(__file__).resolve().parents[3] / "softarm_msgs" / "msg"


class UnknownTypeError(BagError, LookupError):
    """No ``.msg`` definition of a message type could be found."""


def _search_dirs() -> list[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    venv = os.environ.get("VIRTUAL_ENV")
    if venv:
        prefixes.append(venv)
    return [Path(p) / "share" for p in dict.fromkeys(prefixes)]


@cache
def msg_path(msgtype: str) -> Path:
    """Return the ``.msg`` file of ``pkg/msg/Type`` (raises ``UnknownTypeError``)."""
    package, kind, name = _split(msgtype)
    for share in _search_dirs():
        path = share / package / kind / f"{name}.msg"
        if path.is_file():
            return path
    if package == "softarm_msgs" and (_SOURCE_MSGS / f"{name}.msg").is_file():
        return _SOURCE_MSGS / f"{name}.msg"
    raise UnknownTypeError(
        f"no definition of message type {msgtype!r}: {package}/{kind}/{name}.msg is in none "
        f"of {[str(d) for d in _search_dirs()]} (is the package installed and sourced?)"
    )


def _split(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise UnknownTypeError(f"{msgtype!r} is not a message type name like pkg/msg/Type")
    return parts[0], parts[1], parts[2]


def _dependencies(text: str, package: str) -> list[str]:
    """The non-primitive field types of a ``.msg`` text, as ``pkg/msg/Type``, in order."""
    found: list[str] = []
    for line in text.splitlines():
        code = line.split("#", 1)[0].strip()
        if not code:
            continue
        field_type = re.split(r"[\s\[<]", code, maxsplit=1)[0]
        if field_type in _PRIMITIVES:
            continue
        if field_type == "Header":
            field_type = "std_msgs/Header"
        if "/" not in field_type:
            field_type = f"{package}/{field_type}"
        pkg, _, name = field_type.rpartition("/")
        full = f"{pkg.split('/')[0]}/msg/{name}"
        if full not in found:
            found.append(full)
    return found


@cache
def message_definition(msgtype: str) -> str:
    """Return the concatenated ros2msg definition of ``msgtype`` (an MCAP schema's data)."""
    root = msg_path(msgtype).read_text()
    blocks = [root.rstrip("\n")]
    seen = {msgtype}
    stack = list(reversed(_dependencies(root, _split(msgtype)[0])))
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        text = msg_path(dep).read_text()
        package, _, name = _split(dep)
        blocks.append(f"{SEPARATOR}\nMSG: {package}/{name}\n{text.rstrip(chr(10))}")
        stack.extend(reversed(_dependencies(text, package)))
    return "\n".join(blocks) + "\n"


@cache
def type_hash(msgtype: str) -> str:
    """Return the RIHS01 type description hash of ``msgtype``."""
    path = msg_path(msgtype).with_suffix(".json")
    if path.is_file():
        for entry in json.loads(path.read_text()).get("type_hashes", []):
            if entry.get("type_name") == msgtype:
                return str(entry["hash_string"])
    return typestore(msgtype).hash_rihs01(msgtype)


def typestore(*msgtypes: str) -> Typestore:
    """Return a Jazzy typestore with ``softarm_msgs`` and ``msgtypes`` registered."""
    store = _base_typestore()
    missing = [t for t in msgtypes if t not in store.fielddefs]
    for msgtype in missing:
        store.register(get_types_from_msg(message_definition(msgtype), msgtype))
    return store


@cache
def typestore_before(msgtype: str, field: str) -> Typestore:
    """A Jazzy typestore whose ``msgtype`` ends before ``field``: for bags recorded earlier.

    Fields are only ever added at the end of our messages, so an older message is
    today's definition cut before the field that came later.
    """
    lines = msg_path(msgtype).read_text().splitlines()
    cut = next(
        (k for k, line in enumerate(lines) if line.split("#")[0].split()[1:2] == [field]), None
    )
    if cut is None:
        raise UnknownTypeError(f"{msgtype} has no field {field!r}")
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg("\n".join(lines[:cut]) + "\n", msgtype))
    return store


@cache
def _base_typestore() -> Typestore:
    store = get_typestore(Stores.ROS2_JAZZY)
    for name in ("PressureCommand", "ValveState", "ControllerState"):
        msgtype = f"softarm_msgs/msg/{name}"
        store.register(get_types_from_msg(message_definition(msgtype), msgtype))
    return store
