"""The valve parameters every node with valves declares the same way.

``valve_bridge``, ``fake_valve_board`` and ``fake_hardware`` share the register
map (with the board's full scale) and the safety limits, so each parameter has
one name, default, range and description wherever it appears; so do the end
effector's (``declare_effector_config``). The bridge's own rules (command age,
pressure agreement) are ``declare_bridge_config``.
"""

from __future__ import annotations

from rclpy.node import Node

from softarm_common.channels import PRESSURE_CEILING_KPA
from softarm_common.ros import declare
from softarm_driver.valves.bridge import BridgeConfig
from softarm_driver.valves.effector import EFFECTOR_KINDS, FAULT_RULES, EffectorConfig
from softarm_driver.valves.registers import (
    EFFECTOR_TARGETS,
    REGISTER_MAX,
    UNIT_ID_MAX,
    EffectorOutput,
    RegisterMap,
)
from softarm_driver.valves.safety import SafetyConfig

_ADDRESS_MAX = 65530


def declare_register_map(node: Node) -> RegisterMap:
    """Declare ``unit_id``, the register addresses, the scaling and full scale; return the map.

    Raises ``ConfigError`` when ``counts_per_kpa`` disagrees with the full scale.
    """
    return RegisterMap(
        unit_id=declare(
            node,
            "unit_id",
            1,
            "Modbus unit id of the valve board (0, broadcast, is refused: nothing answers it)",
            lo=1,
            hi=UNIT_ID_MAX,
        ),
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
            "Register counts per kPa (100: one count is 0.01 kPa); must match the full scale",
            lo=0.01,
            hi=262.0,
        ),
        full_scale_counts=declare(
            node,
            "full_scale_counts",
            25000,
            "The board's full scale in counts (from its manual), with full_scale_kpa",
            lo=1,
            hi=65535,
        ),
        full_scale_kpa=declare(
            node,
            "full_scale_kpa",
            250.0,
            "The board's full scale in kPa: full_scale_counts counts are this many kPa",
            lo=1.0,
            hi=10000.0,
        ),
        register_bits=declare(
            node,
            "register_bits",
            16,
            "Bits of a setpoint/measured register the board uses (e.g. 12 for a 12-bit DAC)",
            lo=1,
            hi=16,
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
            "Watchdog: vent after this long without a valid command, s (steady clock, and "
            "the simulated clock too under use_sim_time)",
            lo=0.05,
            hi=3600.0,
        ),
        frame_ids=(frame_id, ""),
    )


def declare_bridge_config(node: Node, *, simulated: bool) -> BridgeConfig:
    """Declare the bridge's command-age and pressure-agreement rules; return them."""
    return BridgeConfig(
        max_command_age_s=declare(
            node,
            "max_command_age_s",
            2.0,
            "Reject a command stamped more than this long ago (or ahead) on the node clock, s",
            lo=0.01,
            hi=60.0,
        ),
        accept_unstamped_commands=declare(
            node,
            "accept_unstamped_commands",
            True,
            "Take commands stamped 0 (age unknown; counted). Set false on the real arm",
        ),
        pressure_tolerance_kpa=declare(
            node,
            "pressure_tolerance_kpa",
            25.0,
            "Fault when a measured pressure is further than this from the setpoint, kPa",
            lo=0.1,
            hi=250.0,
        ),
        pressure_settle_s=declare(
            node,
            "pressure_settle_s",
            2.0,
            "... for longer than this (how long the valves need), s",
            lo=0.01,
            hi=60.0,
        ),
        simulated=simulated,
    )


def declare_effector_config(node: Node) -> EffectorConfig:
    """Declare the end effector: its kind, its output on the board, its fault rule."""
    output = EffectorOutput(
        target=declare(
            node,
            "effector_output",
            "coil",
            "Board output of the end effector: a coil, or a holding register",
            choices=EFFECTOR_TARGETS,
        ),
        address=declare(
            node,
            "effector_address",
            1,
            "Address of the end effector's coil or holding register (not the enable coil, "
            "not a setpoint register)",
            lo=0,
            hi=REGISTER_MAX,
        ),
        on_value=declare(
            node,
            "effector_on_value",
            1,
            "effector_output register: the value that turns the end effector on (0 is off)",
            lo=1,
            hi=REGISTER_MAX,
        ),
    )
    return EffectorConfig(
        kind=declare(
            node,
            "effector_kind",
            "none",
            "End effector at the tip: none (the effector service refuses), suction, magnet",
            choices=EFFECTOR_KINDS,
        ),
        on_fault=declare(
            node,
            "effector_on_fault",
            "release",
            "What a vent, fault, watchdog or shutdown does to a grip: release (let go) or "
            "hold (keep gripping); see docs/valves-safety.md",
            choices=FAULT_RULES,
        ),
        output=output,
    )
