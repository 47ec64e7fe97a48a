"""The valve board's Modbus register map and the kPa <-> count conversions.

A board holds one setpoint per channel in consecutive holding registers, one
measured pressure per channel in consecutive input registers, and one coil that
enables the valves (0 vents every channel in hardware). Values are unsigned
16-bit counts of ``1 / counts_per_kpa`` kPa (0.01 kPa by default). The count
``no_reading`` (0xFFFF) in an input register means the channel has no sensor
reading; it becomes NaN.

The conversion to counts is the last gate before a valve: it clips to
``[0, limit_kpa]`` and never yields a count above the limit's count, whatever
the caller passes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from softarm_common.channels import N_CHANNELS, PRESSURE_CEILING_KPA
from softarm_common.errors import CommandRejectedError, ConfigError

#: Largest value of one Modbus register.
REGISTER_MAX = 0xFFFF


@dataclass(frozen=True)
class RegisterMap:
    """Where a valve board keeps setpoints, measurements and the enable coil.

    Raises ``ConfigError`` when the map cannot hold the pressure range: the
    ceiling's count must fit below ``no_reading``.
    """

    #: Modbus unit (device) id of the board.
    unit_id: int = 1
    #: First of six consecutive holding registers: setpoints, channel order.
    setpoint_address: int = 0
    #: First of six consecutive input registers: measured pressures.
    measured_address: int = 0
    #: Coil that enables the valves; 0 vents every channel.
    enable_coil: int = 0
    #: Register counts per kPa (100: one count is 0.01 kPa).
    counts_per_kpa: float = 100.0
    #: Input-register count meaning "no reading" (published as NaN).
    no_reading: int = REGISTER_MAX

    def __post_init__(self) -> None:
        if not 0 <= self.unit_id <= 247:
            raise ConfigError(f"register map: unit_id {self.unit_id} is not in 0..247")
        for name in ("setpoint_address", "measured_address", "enable_coil"):
            value = getattr(self, name)
            if not 0 <= value <= REGISTER_MAX - (N_CHANNELS - 1):
                raise ConfigError(f"register map: {name} {value} leaves no room for 6 channels")
        if not (math.isfinite(self.counts_per_kpa) and self.counts_per_kpa > 0):
            raise ConfigError(
                f"register map: counts_per_kpa must be positive, got {self.counts_per_kpa}"
            )
        if not 0 <= self.no_reading <= REGISTER_MAX:
            raise ConfigError(f"register map: no_reading {self.no_reading} is not 16-bit")
        ceiling = math.floor(PRESSURE_CEILING_KPA * self.counts_per_kpa)
        if ceiling >= min(self.no_reading, REGISTER_MAX + 1):
            raise ConfigError(
                f"register map: {PRESSURE_CEILING_KPA} kPa at counts_per_kpa="
                f"{self.counts_per_kpa} is {ceiling} counts, which does not fit below "
                f"no_reading={self.no_reading}; lower counts_per_kpa"
            )

    def limit_counts(self, limit_kpa: float) -> int:
        """Return the largest count allowed under ``limit_kpa`` (itself capped at the ceiling)."""
        limit = min(float(limit_kpa), PRESSURE_CEILING_KPA)
        if not limit >= 0:
            raise ConfigError(f"pressure limit must be 0..{PRESSURE_CEILING_KPA} kPa, got {limit}")
        return math.floor(limit * self.counts_per_kpa)

    def kpa_to_counts(self, kpa: Sequence[float] | np.ndarray, limit_kpa: float) -> list[int]:
        """Return six register counts for ``kpa``, clipped to ``[0, limit_kpa]``.

        Raises ``CommandRejectedError`` for NaN or a wrong length: such a value
        has no safe count. The result never exceeds ``limit_counts(limit_kpa)``.
        """
        values = np.asarray(kpa, dtype=float)
        if values.shape != (N_CHANNELS,):
            raise CommandRejectedError(
                f"expected {N_CHANNELS} setpoints, got shape {values.shape}"
            )
        if np.isnan(values).any():
            raise CommandRejectedError(f"setpoint is NaN: {values.tolist()}")
        top = self.limit_counts(limit_kpa)
        counts = np.rint(np.clip(values, 0.0, top / self.counts_per_kpa) * self.counts_per_kpa)
        return [min(int(c), top) for c in counts]

    def counts_to_kpa(self, counts: Sequence[int]) -> np.ndarray:
        """Return the pressures of six input-register counts; NaN for ``no_reading``."""
        raw = np.asarray(counts, dtype=float)
        if raw.shape != (N_CHANNELS,):
            raise CommandRejectedError(f"expected {N_CHANNELS} registers, got shape {raw.shape}")
        kpa = raw / self.counts_per_kpa
        kpa[raw == self.no_reading] = np.nan
        return kpa

    def measured_to_counts(self, kpa: Sequence[float] | np.ndarray) -> list[int]:
        """Return six input-register counts for sensor readings; NaN becomes ``no_reading``.

        Readings are clipped to what a register can hold (a sensor may read a
        little below zero or above the ceiling).
        """
        values = np.asarray(kpa, dtype=float)
        if values.shape != (N_CHANNELS,):
            raise CommandRejectedError(f"expected {N_CHANNELS} readings, got shape {values.shape}")
        top = min(self.no_reading, REGISTER_MAX + 1) - 1
        counts = np.rint(np.clip(np.nan_to_num(values, nan=0.0) * self.counts_per_kpa, 0, top))
        return [
            self.no_reading if math.isnan(v) else int(c)
            for v, c in zip(values, counts, strict=True)
        ]

    def to_dict(self) -> dict[str, float | int]:
        """The map as plain values (for diagnostics and logs)."""
        return asdict(self)
