"""How much further the arm moves than the forward model says: the closed loop's step scale.

The closed loop aims each step at the measured gap to the target through F's prediction
of the move. If the arm moves ``gamma`` times what F predicts (another arm instance, a
softer actuator, a kink of an actuator's play where F's sensitivity is flat), each step
overshoots by ``gamma - 1`` of the gap, and for ``gamma > 2`` the error grows from step
to step. ``MoveGain`` estimates ``gamma`` from the steps the loop has seen: the least
squares slope of the measured moves on F's predicted ones, older steps forgotten by a
constant factor, starting from 1 with the weight of one move of ``PRIOR_MOVE_M``. The
controller then aims at the gap divided by ``gamma``. Only ``gamma >= 1`` is used: where
the arm moves less than F says, the model-error estimate closes the rest over the next
steps, while a larger step would reach into pressures F predicts no better.
"""

from __future__ import annotations

import numpy as np

from softarm_common.errors import ConfigError

#: The prior's weight, as one move of this length (m) that went as far as F said.
PRIOR_MOVE_M = 5e-3


class MoveGain:
    """The ratio of measured to predicted moves, within ``[1, max_gain]``; 1 while off."""

    def __init__(self, max_gain: float = 1.0, forgetting: float = 0.7) -> None:
        if not 1.0 <= max_gain <= 5.0:
            raise ConfigError(f"move_gain_max must be in [1, 5], got {max_gain}")
        if not 0.0 < forgetting < 1.0:
            raise ConfigError(f"the move gain's forgetting must be in (0, 1), got {forgetting}")
        self.max_gain = float(max_gain)
        self.forgetting = float(forgetting)
        self.reset()

    @property
    def enabled(self) -> bool:
        """Whether the gain can leave 1."""
        return self.max_gain > 1.0

    @property
    def value(self) -> float:
        """The current estimate, clipped to ``[1, max_gain]``."""
        return float(np.clip(self._along / self._predicted, 1.0, self.max_gain))

    def reset(self) -> None:
        """Forget every move seen: back to the prior (gain 1)."""
        self._along = PRIOR_MOVE_M**2
        self._predicted = PRIOR_MOVE_M**2

    def update(self, predicted_move_m: np.ndarray, measured_move_m: np.ndarray) -> float:
        """Take one step's move as F predicted it and as measured; return the new gain."""
        predicted = np.asarray(predicted_move_m, dtype=float)
        measured = np.asarray(measured_move_m, dtype=float)
        if not (np.isfinite(predicted).all() and np.isfinite(measured).all()):
            return self.value
        # The prior is blended back in as old moves are forgotten, so that a run of
        # standstill steps (no information) returns the gain to 1, not to noise.
        keep, prior = self.forgetting, (1.0 - self.forgetting) * PRIOR_MOVE_M**2
        self._along = keep * self._along + float(measured @ predicted) + prior
        self._predicted = keep * self._predicted + float(predicted @ predicted) + prior
        return self.value
