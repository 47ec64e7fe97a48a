"""The closed loop's move gain: the slope of measured on predicted moves, within its bounds."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_ik.control.move_gain import PRIOR_MOVE_M, MoveGain

MOVE_M = np.array([0.008, -0.004, 0.002])


def test_starts_at_one_and_learns_how_much_further_the_arm_moves() -> None:
    gain = MoveGain(max_gain=3.0, forgetting=0.7)
    assert gain.value == 1.0
    for _ in range(10):
        gain.update(MOVE_M, 2.0 * MOVE_M)
    # The steady state of the forgetting sums, with the prior's weight kept in both.
    seen = float(MOVE_M @ MOVE_M) / (1 - 0.7)
    expected = (2.0 * seen + PRIOR_MOVE_M**2) / (seen + PRIOR_MOVE_M**2)
    assert gain.value == pytest.approx(expected, rel=0.03)
    assert 1.5 < gain.value < 2.0


def test_is_clipped_to_its_bounds() -> None:
    less, more = MoveGain(max_gain=3.0), MoveGain(max_gain=3.0)
    for _ in range(10):
        less.update(MOVE_M, 0.3 * MOVE_M)  # the arm moves less than F says
        more.update(MOVE_M, 10.0 * MOVE_M)
    assert less.value == 1.0
    assert more.value == 3.0


def test_standstill_and_bad_moves_return_it_to_one_and_reset_forgets() -> None:
    gain = MoveGain(max_gain=3.0)
    for _ in range(5):
        gain.update(MOVE_M, 2.5 * MOVE_M)
    risen = gain.value
    assert gain.update(np.full(3, np.nan), MOVE_M) == risen  # a non-finite move is ignored
    for _ in range(20):
        gain.update(np.zeros(3), np.zeros(3))
    assert 1.0 <= gain.value < 1.0 + 0.01 * (risen - 1.0)
    gain.update(MOVE_M, 2.5 * MOVE_M)
    gain.reset()
    assert gain.value == 1.0


def test_off_at_one_and_bad_settings_are_refused() -> None:
    off = MoveGain()
    off.update(MOVE_M, 3.0 * MOVE_M)
    assert not off.enabled and off.value == 1.0
    with pytest.raises(ConfigError, match="move_gain_max"):
        MoveGain(max_gain=6.0)
    with pytest.raises(ConfigError, match="forgetting"):
        MoveGain(max_gain=2.0, forgetting=1.0)
