"""The valve parameters every node with valves declares the same way.

``valve_bridge``, ``fake_valve_board`` and ``fake_hardware`` share the register
map and the safety limits, so each parameter has one name, default, range and
description wherever it appears.
"""

from __future__ import annotations

from rclpy.node import Node

from softarm_common.channels import PRESSURE_CEILING_KPA
from softarm_common.ros import declare
from softarm_driver.valves.registers import RegisterMap
from softarm_driver.valves.safety import SafetyConfig

_ADDRESS_MAX = 65530


def declare_register_map(node: Node) -> RegisterMap:
    """Declare ``unit_id``, the register addresses and ``counts_per_kpa``; return the map."""
    return RegisterMap(
        unit_id=declare(node, "unit_id", 1, "Modbus unit id of the valve board", lo=0, hi=247),
        setpoint_address=declare(
            node,
            "setpoint_address",
            0,
            "First of 6 setpoint holding registers",
            lo=0,
            hi=_ADDRESS_MAX,
        ),
        measured_address=declare(
            node,
            "measured_address",
            0,
            "First of 6 measured-pressure input registers (0xFFFF: no reading)",
            lo=0,
            hi=_ADDRESS_MAX,
        ),
        enable_coil=declare(
            node, "enable_coil", 0, "Coil that enables the valves (0 vents)", lo=0, hi=_ADDRESS_MAX
        ),
        counts_per_kpa=declare(
            node,
            "counts_per_kpa",
            100.0,
            "Register counts per kPa (100: one count is 0.01 kPa)",
            lo=0.01,
            hi=262.0,
        ),
    )


def declare_safety_config(node: Node) -> SafetyConfig:
    """Declare ``max_pressure_kpa``, the slew limit, the watchdog and ``frame_id``."""
    frame_id = declare(
        node, "frame_id", "softarm_base", "Frame a command may name (empty is accepted too)"
    )
    return SafetyConfig(
        max_pressure_kpa=declare(
            node,
            "max_pressure_kpa",
            PRESSURE_CEILING_KPA,
            "Highest setpoint ever applied, kPa (never above the 250 kPa ceiling)",
            lo=0.0,
            hi=PRESSURE_CEILING_KPA,
        ),
        slew_rate_kpa_per_s=declare(
            node,
            "slew_rate_kpa_per_s",
            500.0,
            "Fastest setpoint change, kPa/s (venting is immediate)",
            lo=1.0,
            hi=1.0e6,
        ),
        command_timeout_s=declare(
            node,
            "command_timeout_s",
            7.0,
            "Watchdog: vent after this long (node clock) without a valid command, s",
            lo=0.05,
            hi=3600.0,
        ),
        frame_ids=(frame_id, ""),
    )
