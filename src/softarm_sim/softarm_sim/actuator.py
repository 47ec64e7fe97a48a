"""Pressure to elongation of the six McKibben actuators: valve lag, hysteresis, creep.

Per channel, in this order (see ``config/sim_arm.yaml``):

1. valve: the chamber pressure ``p`` follows the command with a first-order lag,
   time constant ``valve_tau_inflate_s`` while rising, ``valve_tau_deflate_s`` while
   falling. Within one ``step`` the command is constant, so ``p`` moves
   monotonically towards it and its exponential solution is exact at any time.
2. rate-independent hysteresis: a Prandtl-Ishlinskii sum of one-sided play
   operators; operator ``j`` holds an effective pressure in ``[p - w_j, p]``, so on
   loading the actuator lags ``w_j`` behind (more pressure for the same length) and
   on unloading it keeps its length until the pressure falls to it. For a monotone
   input the play output at any time is ``clip(y0, p - w, p)``: exact too.
3. saturation: equilibrium elongation ``gain * extension_max_m * tanh(p_eff / p_sat)``.
4. viscoelastic creep: a share ``creep_fraction`` of that elongation follows with
   time constant ``creep_time_constant_s`` (a Kelvin-Voigt element), so a quick
   staircase leaves the actuator behind on the way up and ahead on the way down
   (a wide loop), while long steps let it settle to the rate-independent loop.

Everything is vectorised over a batch and over the internal substeps of one step
(substeps of at most ``substep_s``); a step costs a handful of numpy operations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from softarm_common.channels import N_CHANNELS
from softarm_sim.config import SimulatorConfig


@lru_cache(maxsize=64)
def _substeps(dt_s: float, substep_s: float) -> tuple[int, float]:
    """Number and length of the equal substeps that cover ``dt_s``."""
    count = max(1, math.ceil(dt_s / substep_s - 1e-9))
    return count, dt_s / count


class ActuatorBank:
    """The six actuator channels of a batch of arms, stepped in simulated time."""

    def __init__(self, config: SimulatorConfig, gains: np.ndarray, batch: int = 1) -> None:
        self.config = config
        self.batch = int(batch)
        self._scale = np.asarray(gains, dtype=float).reshape(N_CHANNELS) * config.extension_max_m
        self._widths = np.asarray(config.hysteresis_play_kpa, dtype=float)
        self._weights = np.asarray(config.hysteresis_weights, dtype=float)
        self._creep = config.creep_fraction
        self._cache: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray, float]] = {}
        self.reset()

    def reset(self) -> None:
        """Vent everything: zero pressure, zero elongation, relaxed creep."""
        shape = (self.batch, N_CHANNELS)
        self.pressure_kpa = np.zeros(shape)
        self._play = np.zeros((*shape, self._widths.size))
        self._creep_m = np.zeros(shape)
        self.elongation_m = np.zeros(shape)

    def _constants(self, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Valve decay factors at each substep end and creep weights, cached per ``dt_s``."""
        constants = self._cache.get(dt_s)
        if constants is None:
            count, h = _substeps(dt_s, self.config.substep_s)
            t = h * np.arange(1, count + 1)
            inflate = np.exp(-t / self.config.valve_tau_inflate_s)[:, None, None]
            deflate = np.exp(-t / self.config.valve_tau_deflate_s)[:, None, None]
            a = math.exp(-h / self.config.creep_time_constant_s)
            # Creep after the step: a**n * creep0 + sum_k (1 - a) a**(n - k) * target_k.
            weights = (1.0 - a) * a ** np.arange(count - 1, -1, -1)
            constants = (inflate, deflate, weights, a**count)
            if len(self._cache) < 64:
                self._cache[dt_s] = constants
        return constants

    def step(self, command_kpa: np.ndarray, dt_s: float) -> np.ndarray:
        """Hold ``command_kpa`` (batch, 6), within limits, for ``dt_s``; return the elongation."""
        inflate, deflate, weights, decay = self._constants(float(dt_s))
        rising = command_kpa > self.pressure_kpa
        factor = np.where(rising, inflate, deflate)
        pressure = command_kpa + (self.pressure_kpa - command_kpa) * factor
        play = np.clip(self._play, pressure[..., None] - self._widths, pressure[..., None])
        target = self._scale * np.tanh((play @ self._weights) * (1.0 / self.config.saturation_kpa))
        settled = (weights @ target.reshape(len(weights), -1)).reshape(target.shape[1:])
        self._creep_m = decay * self._creep_m + self._creep * settled
        self.pressure_kpa = pressure[-1]
        self._play = play[-1]
        self.elongation_m = (1.0 - self._creep) * target[-1] + self._creep_m
        return self.elongation_m


@dataclass(frozen=True)
class StaircaseResponse:
    """An actuator's elongation at the end of each step of a 0 to max to 0 staircase."""

    interval_s: float
    levels_kpa: np.ndarray
    loading_m: np.ndarray
    unloading_m: np.ndarray

    @property
    def loop_width_m(self) -> float:
        """Largest gap between unloading and loading elongation at one pressure level."""
        return float(np.max(self.unloading_m - self.loading_m))

    @property
    def loop_area_m_kpa(self) -> float:
        """Area between the unloading and loading curves (elongation times pressure)."""
        gap = self.unloading_m - self.loading_m
        return float(np.sum(0.5 * (gap[1:] + gap[:-1]) * np.diff(self.levels_kpa)))


def staircase_response(
    config: SimulatorConfig,
    interval_s: float,
    step_kpa: float = 25.0,
    top_kpa: float | None = None,
) -> StaircaseResponse:
    """Drive a nominal actuator (gain 1) up a pressure staircase and back down.

    Each level is held ``interval_s``; the elongation is read at the end of each hold.
    This is the experiment of the paper's Figure 2(b).
    """
    top = config.max_pressure_kpa if top_kpa is None else top_kpa
    levels = np.arange(0.0, top + 1e-9, step_kpa)
    bank = ActuatorBank(config, np.ones(N_CHANNELS))
    loading = []
    for level in levels:
        loading.append(bank.step(np.full((1, N_CHANNELS), level), interval_s)[0, 0])
    unloading = {len(levels) - 1: loading[-1]}
    for index in range(len(levels) - 2, -1, -1):
        unloading[index] = bank.step(np.full((1, N_CHANNELS), levels[index]), interval_s)[0, 0]
    return StaircaseResponse(
        interval_s=float(interval_s),
        levels_kpa=levels,
        loading_m=np.array(loading),
        unloading_m=np.array([unloading[i] for i in range(len(levels))]),
    )
