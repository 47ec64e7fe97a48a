"""``softarm valves``' text: the bridge's answer and a ``ValveState`` for a person to read.

No rclpy in this module.
"""

from __future__ import annotations

import math
from typing import Any

from softarm_common.channels import CHANNEL_NAMES
from softarm_msgs.msg import ValveState

#: ValveState's status constants by value: ``{0: "OK", 1: "VENTED_WATCHDOG", ...}``.
STATUS_NAMES: dict[int, str] = {
    getattr(ValveState, name): name
    for name in ("OK", "VENTED_WATCHDOG", "VENTED_COMMAND", "DEVICE_ERROR", "ESTOP")
}


def status_name(status: int) -> str:
    """The name of a ``ValveState`` status value (``"OK"``, ``"ESTOP"``, ...)."""
    return STATUS_NAMES.get(status, f"UNKNOWN({status})")


def format_answer(verb: str, success: bool, message: str) -> str:
    """The bridge's answer to ``verb`` in one line."""
    outcome = "done" if success else "REFUSED"
    return f"{verb}: {outcome}" + (f": {message}" if message else "")


def _kpa(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.2f}"


def format_valve_state(state: Any) -> str:
    """A ``ValveState`` as a few lines: enabled, status and detail, then kPa per channel."""
    enabled = "ENABLED" if state.enabled else "vented (disabled)"
    detail = f" ({state.detail})" if state.detail else ""
    lines = [
        f"valves {enabled}, status {status_name(state.status)}{detail}",
        f"  {'channel':<8} {'commanded kPa':>14} {'measured kPa':>13}",
    ]
    for name, commanded, measured in zip(
        CHANNEL_NAMES, state.commanded_kpa, state.measured_kpa, strict=False
    ):
        lines.append(f"  {name:<8} {_kpa(commanded):>14} {_kpa(measured):>13}")
    return "\n".join(lines) + "\n"
