"""The valve board's Modbus register map and the kPa <-> count conversions.

A board holds one setpoint per channel in consecutive holding registers, one
measured pressure per channel in consecutive input registers, and one coil that
enables the valves (0 vents every channel in hardware). Values are unsigned
counts of ``1 / counts_per_kpa`` kPa (0.01 kPa by default) in registers of
``register_bits`` bits. The count ``no_reading`` (0xFFFF) in an input register
means the channel has no sensor reading; it becomes NaN.

The board's own scale is part of the map: ``full_scale_counts`` counts are
``full_scale_kpa`` kPa on the board. A map whose ``counts_per_kpa`` disagrees
with that full scale by more than one count at full scale is refused, so that
"250 kPa" in the bridge's units can never be 655 kPa on the board.

The conversion to counts is the last gate before a valve: it clips to
``[0, limit_kpa]``, never yields a count above the limit's count on either
scale, and ``check_counts`` re-checks every value about to be written, in
counts and in the board's kPa.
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
#: Modbus unit id 0 is broadcast: every board obeys and none answers.
BROADCAST_UNIT_ID = 0
#: Highest unit id a Modbus device may have.
UNIT_ID_MAX = 247
#: How far ``counts_per_kpa`` may be from the full scale's ratio: one count at full scale.
SCALE_TOLERANCE_COUNTS = 1.0
#: Where an end effector's output may be: a coil, or a holding register.
EFFECTOR_TARGETS = ("coil", "register")


class ScaleError(CommandRejectedError):
    """A value about to be written lies above the limit on the board's own scale."""


@dataclass(frozen=True)
class RegisterMap:
    """Where a valve board keeps setpoints, measurements and the enable coil, and its scale.

    Raises ``ConfigError`` when the map cannot hold the pressure range (the
    ceiling's count must fit below ``no_reading`` and in ``register_bits``),
    when ``counts_per_kpa`` disagrees with the board's full scale, or when
    ``unit_id`` is the broadcast address 0.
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
    #: The board's full scale: ``full_scale_counts`` counts are ``full_scale_kpa`` kPa.
    full_scale_counts: int = 25000
    full_scale_kpa: float = 250.0
    #: Bits of a setpoint or measurement register the board uses (16: all of it).
    register_bits: int = 16

    def __post_init__(self) -> None:
        if self.unit_id == BROADCAST_UNIT_ID:
            raise ConfigError(
                "register map: unit_id 0 is the Modbus broadcast address: every board on the "
                "bus would obey and none answers, so no write could be read back; set unit_id "
                f"to the board's own id (1..{UNIT_ID_MAX})"
            )
        if not 1 <= self.unit_id <= UNIT_ID_MAX:
            raise ConfigError(f"register map: unit_id {self.unit_id} is not in 1..{UNIT_ID_MAX}")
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
        if not 1 <= self.register_bits <= 16:
            raise ConfigError(f"register map: register_bits {self.register_bits} is not 1..16")
        if not (math.isfinite(self.full_scale_kpa) and self.full_scale_kpa > 0):
            raise ConfigError(
                f"register map: full_scale_kpa must be positive, got {self.full_scale_kpa}"
            )
        if not 1 <= self.full_scale_counts <= self.register_max:
            raise ConfigError(
                f"register map: full_scale_counts {self.full_scale_counts} does not fit in "
                f"{self.register_bits}-bit registers (1..{self.register_max})"
            )
        expected = self.counts_per_kpa * self.full_scale_kpa
        if abs(expected - self.full_scale_counts) > SCALE_TOLERANCE_COUNTS:
            raise ConfigError(
                f"register map: counts_per_kpa={self.counts_per_kpa} disagrees with the "
                f"board's full scale ({self.full_scale_counts} counts = {self.full_scale_kpa} "
                f"kPa, i.e. {self.board_counts_per_kpa:.6g} counts/kPa): at full scale the two "
                f"differ by {abs(expected - self.full_scale_counts):.1f} counts. Set "
                "counts_per_kpa, full_scale_counts and full_scale_kpa from the board's manual"
            )
        ceiling = math.floor(PRESSURE_CEILING_KPA * self.counts_per_kpa)
        if ceiling >= min(self.no_reading, self.register_max + 1):
            raise ConfigError(
                f"register map: {PRESSURE_CEILING_KPA} kPa at counts_per_kpa="
                f"{self.counts_per_kpa} is {ceiling} counts, which does not fit below "
                f"no_reading={self.no_reading} in {self.register_bits}-bit registers; "
                "lower counts_per_kpa"
            )

    @property
    def register_max(self) -> int:
        """Largest count a ``register_bits``-bit register holds."""
        return (1 << self.register_bits) - 1

    @property
    def board_counts_per_kpa(self) -> float:
        """Counts per kPa as the board sees them: its full scale's ratio."""
        return self.full_scale_counts / self.full_scale_kpa

    def board_kpa(self, counts: Sequence[int] | np.ndarray) -> np.ndarray:
        """Return what ``counts`` are on the board's own scale, kPa."""
        return np.asarray(counts, dtype=float) * (self.full_scale_kpa / self.full_scale_counts)

    def board_kpa_of(self, count: int) -> float:
        """What one count is on the board's own scale, kPa: ``board_kpa`` without an array.

        The same float multiplication, so the same value to the last bit; the checks
        before every write use it, where six small arrays would cost more than the rule.
        """
        return float(count) * (self.full_scale_kpa / self.full_scale_counts)

    def limit_counts(self, limit_kpa: float) -> int:
        """Return the largest count allowed under ``limit_kpa`` (itself capped at the ceiling).

        Below the limit on both scales: the bridge's (``counts_per_kpa``) and the
        board's (``full_scale_counts / full_scale_kpa``).
        """
        limit = min(float(limit_kpa), PRESSURE_CEILING_KPA)
        if not limit >= 0:
            raise ConfigError(f"pressure limit must be 0..{PRESSURE_CEILING_KPA} kPa, got {limit}")
        ours = math.floor(limit * self.counts_per_kpa)
        board = math.floor(limit * self.full_scale_counts / self.full_scale_kpa)
        while board > 0 and self.board_kpa_of(board) > limit:  # floating-point edge
            board -= 1
        return min(ours, board, self.full_scale_counts)

    def check_counts(self, counts: Sequence[int], limit_kpa: float) -> list[int]:
        """Return ``counts`` if every one may be written under ``limit_kpa``; else raise.

        The last look before a write, independent of how the counts were made:
        each must be an integer in ``0..limit_counts(limit_kpa)``, within the
        board's full scale, and at most ``limit_kpa`` on the board's own scale.
        Raises ``ScaleError`` naming the channel otherwise.
        """
        limit = min(float(limit_kpa), PRESSURE_CEILING_KPA)
        top = self.limit_counts(limit)
        values = list(counts)
        if len(values) != N_CHANNELS:
            raise ScaleError(f"expected {N_CHANNELS} setpoint counts, got {len(values)}")
        for channel, count in enumerate(values):
            if isinstance(count, bool) or not isinstance(count, int):
                raise ScaleError(f"channel {channel}: count {count!r} is not an integer")
            board_kpa = self.board_kpa_of(count)
            if not 0 <= count <= top or board_kpa > limit:
                raise ScaleError(
                    f"channel {channel}: {count} counts is {board_kpa:.3f} kPa on the board's "
                    f"scale, above the {limit} kPa limit ({top} counts); not written"
                )
        return values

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
        return [max(0, min(int(c), top)) for c in counts]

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
        top = min(self.no_reading, self.register_max + 1) - 1
        counts = np.rint(np.clip(np.nan_to_num(values, nan=0.0) * self.counts_per_kpa, 0, top))
        return [
            self.no_reading if math.isnan(v) else int(c)
            for v, c in zip(values, counts, strict=True)
        ]

    def to_dict(self) -> dict[str, float | int]:
        """The map as plain values (for diagnostics and logs)."""
        return asdict(self)

    def check_effector(self, output: EffectorOutput) -> None:
        """Raise ``ConfigError`` if ``output`` shares an address with the valves' own.

        A coil on the enable coil would enable the valves with the gripper; a
        register among the six setpoints would write a pressure.
        """
        if output.target == "coil" and output.address == self.enable_coil:
            raise ConfigError(
                f"effector_address {output.address} is the enable coil (enable_coil): give "
                "the end effector its own coil"
            )
        first, last = self.setpoint_address, self.setpoint_address + N_CHANNELS - 1
        if output.target == "register" and first <= output.address <= last:
            raise ConfigError(
                f"effector_address {output.address} is one of the setpoint registers "
                f"({first}..{last}): give the end effector its own holding register"
            )


@dataclass(frozen=True)
class EffectorOutput:
    """The board's output that drives the end effector, and how on and off are written.

    ``target`` ``coil``: the coil at ``address``, set for on. ``register``: the holding
    register at ``address``, ``on_value`` for on and 0 for off. Raises ``ConfigError``
    for an unknown target, an address off the map, or an ``on_value`` that is 0 (off)
    or not 16-bit.
    """

    target: str = "coil"
    address: int = 1
    on_value: int = 1

    def __post_init__(self) -> None:
        if self.target not in EFFECTOR_TARGETS:
            raise ConfigError(
                f"effector_output {self.target!r}: use one of {', '.join(EFFECTOR_TARGETS)}"
            )
        if not 0 <= self.address <= REGISTER_MAX:
            raise ConfigError(f"effector_address {self.address} is not 0..{REGISTER_MAX}")
        if self.target == "register" and not 1 <= self.on_value <= REGISTER_MAX:
            raise ConfigError(
                f"effector_on_value {self.on_value} must be 1..{REGISTER_MAX} (0 is off)"
            )

    def encode(self, on: bool) -> int:
        """The value to write for ``on``: 1 or 0 for a coil, ``on_value`` or 0 for a register."""
        if self.target == "coil":
            return int(bool(on))
        return self.on_value if on else 0

    def decode(self, raw: int) -> bool | None:
        """What a value read back means: True (on), False (off), None (neither: a fault)."""
        value = int(raw)
        if value == 0:
            return False
        if value == self.encode(True):
            return True
        return None

    def where(self) -> str:
        """The output's address, for messages."""
        if self.target == "coil":
            return f"coil {self.address}"
        return f"holding register {self.address} (on = {self.on_value})"
