"""What every softarm package shares.

The modules at this level import no rclpy: ``channels`` (channel order and the
pressure ceiling) and ``errors`` (the project's exception types). The ``ros``
subpackage holds the node plumbing that every node uses the same way.
"""

from softarm_common.channels import (
    CHANNEL_NAMES,
    N_CHANNELS,
    PRESSURE_CEILING_KPA,
    check_pressure_kpa,
)
from softarm_common.errors import CommandRejectedError, ConfigError, SoftarmError

__all__ = [
    "CHANNEL_NAMES",
    "N_CHANNELS",
    "PRESSURE_CEILING_KPA",
    "CommandRejectedError",
    "ConfigError",
    "SoftarmError",
    "check_pressure_kpa",
]
