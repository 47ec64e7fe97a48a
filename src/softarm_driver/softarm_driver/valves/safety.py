"""What pressure may reach the actuators: the valve bridge's safety state machine.

Pure and clocked from outside: every call takes ``now_s`` (seconds on whatever
clock the caller runs: the valve bridge passes a steady clock, the simulator its
simulated clock), and optionally ``arm_s``, a second clock (the bridge passes
the node's simulated clock when the arm is simulated). With two clocks the
watchdog trips when either says the command is too old, so a held or stepped
clock cannot hold the watchdog; the slew limit then runs on the arm's clock,
because a simulated arm's valves move in simulated time (at ten times real time
a wall-clock slew limit would let them reach a command only after ten periods).
A real arm has one clock, the steady one. The arm is worn by a person; the rules
are:

- every setpoint lies in ``[0, max_pressure_kpa]``, and ``max_pressure_kpa``
  itself is never above ``PRESSURE_CEILING_KPA`` (250 kPa);
- a command with NaN, infinity, the wrong length, or an unknown frame is
  rejected, its reason counted, and the last valid command stays;
- setpoints move toward the command at no more than ``slew_rate_kpa_per_s``
  (venting is immediate: zero is always safe);
- no valid command for ``command_timeout_s`` vents (VENTED_WATCHDOG) and
  disables: valves stay vented until re-enabled and a new command arrives;
- a device fault vents (DEVICE_ERROR) and disables until re-enabled; so does
  an emergency stop (ESTOP);
- the vent request vents (VENTED_COMMAND) and latches until re-enabled, as
  disabling does: a command never overrides a vent;
- enabling never re-applies an old command: it vents until a command arrives.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from softarm_common.channels import N_CHANNELS, PRESSURE_CEILING_KPA, check_pressure_kpa
from softarm_common.errors import CommandRejectedError, ConfigError


class Status(IntEnum):
    """Valve status; the values are softarm_msgs/ValveState's constants."""

    OK = 0
    VENTED_WATCHDOG = 1
    VENTED_COMMAND = 2
    DEVICE_ERROR = 3
    ESTOP = 4


#: A stronger vent is never replaced by a weaker one (vent during an e-stop stays ESTOP).
_SEVERITY = {
    Status.VENTED_COMMAND: 1,
    Status.VENTED_WATCHDOG: 2,
    Status.DEVICE_ERROR: 3,
    Status.ESTOP: 4,
}

#: Why a command can be rejected, as counted in ``SafetyMachine.rejected``: the first
#: four by ``command``, the rest by a caller that checks stamps and clocks first.
REJECT_REASONS = (
    "wrong_length",
    "non_finite",
    "not_numbers",
    "unknown_frame",
    "stale_stamp",
    "future_stamp",
    "clock_not_started",
)


@dataclass(frozen=True)
class SafetyConfig:
    """The limits; each is a valve_bridge parameter of the same name."""

    #: Highest setpoint ever applied, kPa (at most the 250 kPa ceiling).
    max_pressure_kpa: float = PRESSURE_CEILING_KPA
    #: Fastest setpoint change, kPa per second, up or down.
    slew_rate_kpa_per_s: float = 500.0
    #: Longest gap between valid commands before the watchdog vents, seconds.
    command_timeout_s: float = 7.0
    #: Frames a command may name (the empty frame means softarm_base).
    frame_ids: tuple[str, ...] = ("softarm_base", "")

    def __post_init__(self) -> None:
        if not 0.0 <= self.max_pressure_kpa <= PRESSURE_CEILING_KPA:
            raise ConfigError(
                f"max_pressure_kpa must be 0..{PRESSURE_CEILING_KPA} kPa, "
                f"got {self.max_pressure_kpa}"
            )
        if not (math.isfinite(self.slew_rate_kpa_per_s) and self.slew_rate_kpa_per_s > 0):
            raise ConfigError(
                f"slew_rate_kpa_per_s must be positive and finite, got {self.slew_rate_kpa_per_s}"
            )
        if not (math.isfinite(self.command_timeout_s) and self.command_timeout_s > 0):
            raise ConfigError(
                f"command_timeout_s must be positive and finite, got {self.command_timeout_s}"
            )


@dataclass(frozen=True)
class SafetyOutput:
    """What to apply now: six setpoints, the enable coil, and why."""

    setpoint_kpa: np.ndarray
    enabled: bool
    status: Status
    detail: str


class SafetyMachine:
    """Turns commands, requests and faults into the setpoints that may be applied."""

    def __init__(self, config: SafetyConfig, *, enabled: bool = False) -> None:
        self.config = config
        self._enabled = enabled
        self._vent: tuple[Status, str] | None = None
        self._target: np.ndarray | None = None
        self._last_command_s: float | None = None
        self._last_command_arm_s: float | None = None
        self._last_step_s: float | None = None
        self._last_step_arm_s: float | None = None
        self._enabled_s: float | None = None
        self._applied = np.zeros(N_CHANNELS)
        #: Rejected commands by reason (see ``REJECT_REASONS``).
        self.rejected: Counter[str] = Counter()
        #: The last rejection's message.
        self.last_rejection = ""
        #: Valid commands received, and how many of them had a value clipped.
        self.accepted = 0
        self.clipped = 0
        #: Vents by status (watchdog trips, device faults, e-stops, requests).
        self.vents: Counter[str] = Counter()

    # ----- inputs
    def command(
        self,
        values: Sequence[float] | np.ndarray,
        now_s: float,
        frame_id: str = "",
        arm_s: float | None = None,
    ) -> bool:
        """Take a pressure command; return False (and count why) when it is rejected.

        A valid command feeds the watchdog (at ``now_s`` and, if given, ``arm_s``)
        and becomes the target; while vented it is remembered but not applied.
        """
        if frame_id not in self.config.frame_ids:
            return self.reject(
                "unknown_frame",
                f"frame {frame_id!r} is not one of {list(self.config.frame_ids)}",
            )
        try:
            pressures = check_pressure_kpa(values)
        except (TypeError, ValueError) as error:
            return self.reject(_reason(values, error), str(error))
        limited = _clip(pressures, 0.0, self.config.max_pressure_kpa)
        self.accepted += 1
        self.clipped += int(bool((limited != pressures).any()))
        if self._vent is not None:
            return True  # valid, counted, but a latched vent is never overridden
        self._target = limited
        self._last_command_s = float(now_s)
        self._last_command_arm_s = None if arm_s is None else float(arm_s)
        return True

    def reject(self, reason: str, message: str) -> bool:
        """Count a command rejected for ``reason`` (one of ``REJECT_REASONS``); return False."""
        if reason not in REJECT_REASONS:
            raise ValueError(f"unknown rejection reason {reason!r}: use one of {REJECT_REASONS}")
        self.rejected[reason] += 1
        self.last_rejection = f"{reason}: {message}"
        return False

    def enable(self, now_s: float, arm_s: float | None = None) -> None:
        """Enable the valves; they stay vented until the next valid command."""
        if self._enabled and self._vent is None:
            return
        self._enabled = True
        self._enabled_s = float(now_s)
        self._vent = None
        self._target = None
        self._last_command_s = None
        self._last_command_arm_s = None
        del arm_s  # enabling starts no clock: the watchdog runs from the first command

    def disable(self, detail: str = "disabled on request") -> None:
        """Vent and disable: valves stay vented until re-enabled."""
        self._latch(Status.VENTED_COMMAND, detail, disable=True)

    def vent(self, detail: str = "vented on request: call enable to resume") -> None:
        """Vent every channel and latch: only ``enable`` resumes, never a command."""
        self._latch(Status.VENTED_COMMAND, detail, disable=True)

    def estop(self, detail: str) -> None:
        """Emergency stop: vent and disable until re-enabled."""
        self._latch(Status.ESTOP, detail, disable=True)

    def device_fault(self, detail: str) -> None:
        """The board failed: vent and disable until re-enabled."""
        self._latch(Status.DEVICE_ERROR, detail, disable=True)

    # ----- output
    @property
    def enabled(self) -> bool:
        """True while a person's enable holds (no disabling vent since)."""
        return self._enabled

    @property
    def status(self) -> Status:
        """The current status (as of the last ``step``)."""
        return self._vent[0] if self._vent is not None else self._idle_status()

    def step(self, now_s: float, arm_s: float | None = None) -> SafetyOutput:
        """Advance to ``now_s`` (and ``arm_s`` on the second clock); return what to apply."""
        now_s = float(now_s)
        last, self._last_step_s = self._last_step_s, now_s
        if last is not None and now_s < last:
            self._latch(
                Status.VENTED_WATCHDOG,
                f"clock went back from {last:.3f} s to {now_s:.3f} s",
                disable=True,
            )
        dt = 0.0 if last is None else max(0.0, now_s - last)
        if arm_s is not None:
            arm_s = float(arm_s)
            last_arm, self._last_step_arm_s = self._last_step_arm_s, arm_s
            if last_arm is not None and arm_s < last_arm:
                self._latch(
                    Status.VENTED_WATCHDOG,
                    f"arm clock went back from {last_arm:.3f} s to {arm_s:.3f} s",
                    disable=True,
                )
            dt = 0.0 if last_arm is None else max(0.0, arm_s - last_arm)
        following = self._vent is None and self._enabled and self._target is not None
        if following and self._last_command_s is not None:
            ages = [("", now_s - self._last_command_s)]
            if arm_s is not None and self._last_command_arm_s is not None:
                ages.append((" of arm time", arm_s - self._last_command_arm_s))
            for clock, age in ages:
                if age > self.config.command_timeout_s:
                    self._latch(
                        Status.VENTED_WATCHDOG,
                        f"watchdog: no valid command for {age:.3f} s{clock} "
                        f"(command_timeout_s={self.config.command_timeout_s})",
                        disable=True,
                    )
                    following = False
                    break
        if following and self._target is not None:
            step = self.config.slew_rate_kpa_per_s * dt
            self._applied = self._applied + _clip(self._target - self._applied, -step, step)
            self._applied = _clip(self._applied, 0.0, self.config.max_pressure_kpa)
        else:
            self._applied = np.zeros(N_CHANNELS)
        if self._vent is not None:
            status, detail = self._vent
        else:
            status, detail = self._idle_status(), self._idle_detail(now_s)
        return SafetyOutput(
            setpoint_kpa=self._applied.copy(),
            enabled=self._enabled and self._vent is None,
            status=status,
            detail=detail,
        )

    def counters(self) -> dict[str, int]:
        """Every counter, flat, for diagnostics."""
        out = {"accepted": self.accepted, "clipped": self.clipped}
        out.update({f"rejected_{r}": self.rejected[r] for r in REJECT_REASONS})
        out.update({f"vents_{s.name.lower()}": self.vents[s.name] for s in _SEVERITY})
        return out

    # ----- internals
    def _latch(self, status: Status, detail: str, *, disable: bool) -> None:
        self.vents[status.name] += 1
        if disable:
            self._enabled = False
        self._target = None
        if self._vent is None or _SEVERITY[status] >= _SEVERITY[self._vent[0]]:
            self._vent = (status, detail)
        self._applied = np.zeros(N_CHANNELS)

    def _idle_status(self) -> Status:
        return Status.OK if self._enabled else Status.VENTED_COMMAND

    def _idle_detail(self, now_s: float) -> str:
        if not self._enabled:
            return "disabled: call enable"
        if self._target is None or self._last_command_s is None:
            since = "" if self._enabled_s is None else f" (enabled at {self._enabled_s:.3f} s)"
            return f"enabled, waiting for a command{since}"
        return f"following commands (last valid one {now_s - self._last_command_s:.3f} s ago)"


def _clip(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``values`` limited to ``[lo, hi]``: ``np.clip``'s result, without its dispatch.

    On six values ``np.clip``'s argument handling costs more than the comparison;
    this is on every command's path (docs/results/benchmarks.md, valve bridge).
    """
    return np.minimum(np.maximum(values, lo), hi)


def _reason(values: object, error: Exception) -> str:
    """Why ``check_pressure_kpa`` refused ``values``: their length, or their numbers."""
    try:
        shape = np.shape(values)
    except ValueError:
        return "wrong_length"
    if shape != (N_CHANNELS,):
        return "wrong_length"
    return "non_finite" if isinstance(error, CommandRejectedError) else "not_numbers"
