"""An observer of the actuators' hysteresis: play operators on the commanded pressures.

A McKibben actuator's length depends on where it sits in its hysteresis loop, which a
window of the last three commands cannot tell: after the pressure turns, the first
tens of kPa of travel move the actuator little (the braid's and the rubber's play),
and how far it has travelled since the turn decides how much the next step moves it.
A play operator of radius ``r`` (a dead band ``2 r`` wide, the classical backlash
element of Prandtl-Ishlinskii hysteresis models) is a state ``y`` that the pressure
``u`` drags along: ``y = clip(y, u - r, u + r)``. Its *lag* ``(y - u) / r`` is -1
while the pressure has been rising for at least ``2 r``, +1 while it has been
falling, and in between just after a turn: exactly the information F misses. F gets
the lags of a few radii for every channel at every step of its window (see
``softarm_ik.learn.models.ForwardModel``); the radii are a training option, fixed,
not fitted, and not the simulated arm's own play widths.

The state is kept for every channel and radius, (6, R) in kPa, and depends on the
whole command history. Where that history starts (a campaign's first frame, a
controller's reset), the pressure is taken to have come down to its first value
(``start``): that is where venting leaves the operators, and any wrong guess is
forgotten after one move of ``2 r`` in one direction.

This module is numpy only; ``softarm_ik.learn.models`` has the same operator in torch
(the tests hold the two together).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from softarm_common.channels import N_CHANNELS
from softarm_common.errors import ConfigError


def check_radii(radii_kpa: Sequence[float]) -> tuple[float, ...]:
    """The radii as a tuple of floats; ConfigError unless each is finite and > 0 kPa."""
    radii = tuple(float(r) for r in radii_kpa)
    if any(not np.isfinite(r) or r <= 0.0 for r in radii):
        raise ConfigError(f"play radii {list(radii)} kPa: each must be finite and > 0")
    return radii


def start(pressure_kpa: np.ndarray, radii_kpa: np.ndarray) -> np.ndarray:
    """The state (..., 6, R) where the pressure has just come down to ``pressure_kpa``."""
    return np.asarray(pressure_kpa, dtype=float)[..., None] + np.asarray(radii_kpa, dtype=float)


def update(state_kpa: np.ndarray, pressure_kpa: np.ndarray, radii_kpa: np.ndarray) -> np.ndarray:
    """The state after ``pressure_kpa`` (..., 6) is applied: a new array (..., 6, R)."""
    u = np.asarray(pressure_kpa, dtype=float)[..., None]
    return np.clip(state_kpa, u - radii_kpa, u + radii_kpa)


def lags(state_kpa: np.ndarray, pressure_kpa: np.ndarray, radii_kpa: np.ndarray) -> np.ndarray:
    """Each operator's lag ``(y - u) / r`` in [-1, 1]: (..., 6, R)."""
    return (state_kpa - np.asarray(pressure_kpa, dtype=float)[..., None]) / radii_kpa


def states(pressure_kpa: np.ndarray, first: np.ndarray, radii_kpa: np.ndarray) -> np.ndarray:
    """The state after each row of a command sequence (N, 6): (N, 6, R) kPa.

    ``first`` (N,) bool marks the rows where a history starts (a new episode: the arm's
    past is unknown), where the state is ``start`` of that row's pressure.
    """
    u = np.asarray(pressure_kpa, dtype=float).reshape(-1, N_CHANNELS)
    radii = np.asarray(radii_kpa, dtype=float)
    out = np.empty((len(u), N_CHANNELS, len(radii)))
    if not len(u):
        return out
    if not bool(np.asarray(first)[0]):
        raise ConfigError("the first row of a command sequence must start a history")
    state = start(u[0], radii)
    for k, (row, new) in enumerate(zip(u, np.asarray(first, dtype=bool), strict=True)):
        state = start(row, radii) if new else update(state, row, radii)
        out[k] = state
    return out
