"""The span of the pressures a model was trained on: where its forward model is known.

The paper's campaign draws each segment's three pressures with a fixed sum and gives
both segments the same draw, so its commands fill a plane (two dimensions, plus the
protocol's few kPa of noise) of the six-channel pressure space. F is fitted there and
nowhere else, and an inverse model trained by consistency alone (``f+c``) can answer
outside it, where F's extrapolation happens to agree with G. The closed loop's
null-space pull toward G's answer then drags the redundant pressures out of the data
and onto F's guesswork. ``PressureSpan`` is the affine subspace the training commands
spread over (their mean and the principal directions whose spread is at least
``min_spread_kpa``: three times the campaign's noise, and at least ``MIN_SPREAD_KPA``);
the controller pulls toward G's answer projected onto it. A campaign that spreads over
every direction gives the whole space, and the projection changes nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from softarm_common.channels import N_CHANNELS
from softarm_common.errors import ConfigError

#: A principal direction of the training commands belongs to the span when their
#: standard deviation along it is at least this many times the campaign's noise per
#: channel: the noise spreads that much along every direction, the draws far more.
SPREAD_PER_NOISE = 3.0

#: ... and at least this (a campaign whose noise is not recorded, or is small): a tenth
#: of what the fixed-sum draws spread (about 80 kPa).
MIN_SPREAD_KPA = 10.0


def min_spread_kpa(noise_kpa: float | None) -> float:
    """The spread a direction needs to be in the span of a campaign with this noise."""
    return (
        MIN_SPREAD_KPA if noise_kpa is None else max(MIN_SPREAD_KPA, SPREAD_PER_NOISE * noise_kpa)
    )


#: Fewest commands a span is fitted on (a covariance of six channels needs far more).
MIN_SPAN_COMMANDS = 50


@dataclass(frozen=True)
class PressureSpan:
    """``mean_kpa`` (6) and ``basis`` (6, k): orthonormal columns, largest spread first."""

    mean_kpa: np.ndarray
    basis: np.ndarray

    @classmethod
    def fit(
        cls, pressures_kpa: np.ndarray, min_spread_kpa: float = MIN_SPREAD_KPA
    ) -> PressureSpan:
        """The span of commands (N, 6): the directions they spread ``min_spread_kpa`` along."""
        commands = np.asarray(pressures_kpa, dtype=float)
        if commands.ndim == 2:
            commands = commands[np.isfinite(commands).all(axis=1)]
        if commands.ndim != 2 or commands.shape[1] != N_CHANNELS:
            raise ConfigError(
                f"a pressure span needs (N, {N_CHANNELS}) commands, got {commands.shape}"
            )
        if len(commands) < MIN_SPAN_COMMANDS:
            raise ConfigError(
                f"a pressure span needs at least {MIN_SPAN_COMMANDS} finite commands, "
                f"got {len(commands)}"
            )
        mean = commands.mean(axis=0)
        _, singular, vt = np.linalg.svd(commands - mean, full_matrices=False)
        spread_kpa = singular / math.sqrt(len(commands))
        return cls(mean, vt[spread_kpa >= min_spread_kpa].T.copy())

    @property
    def dimensions(self) -> int:
        """How many directions the training commands spread along."""
        return int(self.basis.shape[1])

    def project(self, pressure_kpa: np.ndarray) -> np.ndarray:
        """The nearest point of the span to each ``pressure_kpa`` (..., 6, kPa; not clipped)."""
        offset = np.asarray(pressure_kpa, dtype=float) - self.mean_kpa
        return self.mean_kpa + (offset @ self.basis) @ self.basis.T

    def to_dict(self) -> dict[str, list]:
        """JSON-ready form, for the model file's meta document."""
        return {"mean_kpa": self.mean_kpa.tolist(), "basis": self.basis.T.tolist()}

    @classmethod
    def from_dict(cls, data: object) -> PressureSpan:
        """Rebuild a span from ``to_dict`` output; ``ConfigError`` saying what is wrong."""
        if not isinstance(data, Mapping) or set(data) != {"mean_kpa", "basis"}:
            raise ConfigError("pressure_span must hold exactly 'mean_kpa' and 'basis'")
        try:
            mean = np.asarray(data["mean_kpa"], dtype=float)
            rows = np.asarray(data["basis"], dtype=float)
        except (TypeError, ValueError):
            raise ConfigError("pressure_span.mean_kpa and .basis must be numbers") from None
        if mean.shape != (N_CHANNELS,) or not np.isfinite(mean).all():
            raise ConfigError(f"pressure_span.mean_kpa must be {N_CHANNELS} finite numbers")
        if rows.size == 0:
            rows = rows.reshape(0, N_CHANNELS)
        if (
            rows.ndim != 2
            or rows.shape[1] != N_CHANNELS
            or not np.isfinite(rows).all()
            or not np.allclose(rows @ rows.T, np.eye(len(rows)), atol=1e-6)
        ):
            raise ConfigError(
                f"pressure_span.basis must be at most {N_CHANNELS} orthonormal rows of "
                f"{N_CHANNELS} numbers"
            )
        return cls(mean, rows.T.copy())
