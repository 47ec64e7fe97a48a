"""Channel order and the pressure ceiling, the two facts every package must agree on."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from softarm_common.errors import CommandRejectedError

#: Actuator channels in message order; segment 1 is the one at the forearm.
CHANNEL_NAMES: tuple[str, ...] = ("s1_a", "s1_b", "s1_c", "s2_a", "s2_b", "s2_c")
N_CHANNELS = len(CHANNEL_NAMES)

#: The actuators' rated maximum. No configuration may set a limit above it.
PRESSURE_CEILING_KPA = 250.0


def check_pressure_kpa(values: Sequence[float] | np.ndarray) -> np.ndarray:
    """Return ``values`` as a float array of six finite pressures, or raise.

    Raises ``CommandRejectedError`` naming the problem: a command that is not six
    numbers, or holds NaN or infinity, must never reach a valve. Range is not
    checked here: clipping to a limit is the caller's policy.
    """
    array = np.asarray(values, dtype=float)
    if array.shape != (N_CHANNELS,):
        raise CommandRejectedError(
            f"expected {N_CHANNELS} pressures {CHANNEL_NAMES}, got shape {array.shape}"
        )
    bad = ~np.isfinite(array)
    if bad.any():
        names = ", ".join(f"{CHANNEL_NAMES[i]}={array[i]}" for i in np.flatnonzero(bad))
        raise CommandRejectedError(f"non-finite pressure: {names}")
    return array
