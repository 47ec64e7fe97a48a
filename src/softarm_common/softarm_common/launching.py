"""The command line of a node process: where its executable is, and its ``--ros-args``.

The supervisor, the test harness and the benchmarks all start installed node
executables as processes; this is the one way their argv is built. No rclpy here.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from softarm_common.errors import ConfigError


def find_executable(package: str, executable: str, prefixes: Iterable[str | Path] = ()) -> Path:
    """Find ``lib/<package>/<executable>`` under ``prefixes``, as ``ros2 run`` does.

    ``prefixes`` defaults to AMENT_PREFIX_PATH's entries.
    """
    search = [str(p) for p in prefixes] or [
        p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p
    ]
    for prefix in search:
        candidate = Path(prefix) / "lib" / package / executable
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise ConfigError(
        f"no executable {executable!r} of package {package!r} under {os.pathsep.join(search)} "
        "(run 'make setup' and 'source env.sh')"
    )


def write_params_file(path: str | Path, parameters: Mapping[str, Any]) -> Path:
    """Write ``parameters`` as a ROS parameters file for any node (``/**``); return its path."""
    path = Path(path)
    path.write_text(
        yaml.safe_dump({"/**": {"ros__parameters": dict(parameters)}}, sort_keys=False)
    )
    return path


def node_command(
    command: Sequence[str | Path],
    *,
    namespace: str | None = None,
    name: str | None = None,
    remap: Mapping[str, str] | None = None,
    params_file: str | Path | None = None,
) -> list[str]:
    """The argv that runs ``command`` (an executable and its own arguments) as a node.

    Namespace, node name and remappings become ``-r`` rules and ``params_file`` a
    ``--params-file``, all after ``--ros-args``; with none of them, ``command`` as is.
    """
    ros_args: list[str] = []
    if namespace:
        ros_args += ["-r", f"__ns:={namespace}"]
    if name:
        ros_args += ["-r", f"__node:={name}"]
    for source, target in (remap or {}).items():
        ros_args += ["-r", f"{source}:={target}"]
    if params_file is not None:
        ros_args += ["--params-file", str(params_file)]
    argv = [str(part) for part in command]
    return [*argv, "--ros-args", *ros_args] if ros_args else argv
