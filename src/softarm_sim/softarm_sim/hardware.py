"""Fake hardware without ROS: the simulated arm behind a valve gate, on a simulated clock.

``HardwareSim`` is what the ``fake_hardware`` node runs. It keeps simulated time in
integer nanoseconds and turns "advance to t" into the stream of things the node
publishes, in order: valve states, mocap samples and clock ticks, each at its own
period in simulated time. A stream's next sample is due one period after its last,
and ``advance_to(..., close=True)`` samples every stream at the end time itself,
so a lock-step period ``[t, t + P]`` ends with everything stamped exactly ``t + P``
and the clock tick last.

Two ways in for pressures:
- ``command`` (the ``topics`` interface): a ``SafetyMachine``, the valve bridge's own
  rules, decides what is applied (clipping, rejection, watchdog, vent, enable);
- ``set_setpoints`` (the ``devices`` interface): what a Modbus client wrote to the
  board, applied as is (within ``[0, max_pressure_kpa]``: the arm's, or the lower
  ``max_pressure_kpa`` given) while the board is enabled.

Between two sample instants the setpoint is held; the gate is evaluated once per
instant, for the interval that ends there (so a command takes effect from the
instant it arrives, slew-limited over that first interval).

The end effector: in ``topics`` the valve bridge's ``EffectorRules`` decide it
(``grip``; a vent applies the fault rule), in ``devices`` it is what the board's
output holds (``set_setpoints``). A ``SimObject``, when given, follows the true tip
and the effector at every instant (and at once on ``grip``); each pose sample then
carries the object's pose too.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from softarm_common.channels import N_CHANNELS
from softarm_common.errors import ConfigError
from softarm_driver.valves.effector import EffectorRules, EffectorStatus, LogFn
from softarm_driver.valves.safety import SafetyMachine, SafetyOutput, Status
from softarm_sim.arm import MocapSample, SimulatedArm
from softarm_sim.payload import SimObject

NS_PER_S = 1_000_000_000


def seconds_to_ns(seconds: float) -> int:
    """Seconds as integer nanoseconds (rounded to the nearest)."""
    return round(float(seconds) * NS_PER_S)


@dataclass(frozen=True)
class ValveSample:
    """What ``valve_state`` reports at ``stamp_ns``."""

    stamp_ns: int
    commanded_kpa: np.ndarray
    measured_kpa: np.ndarray
    enabled: bool
    status: int
    detail: str
    #: The end effector's state (topics interface with effector rules; else None).
    effector: EffectorStatus | None = None


@dataclass(frozen=True)
class ObjectPose:
    """The object's true pose in ``softarm_base`` (m), and whether the effector holds it."""

    position_m: np.ndarray
    orientation_xyzw: np.ndarray
    attached: bool


@dataclass(frozen=True)
class PoseSample:
    """A mocap sample of the tip at ``stamp_ns`` (``sample.valid`` False: a dropout).

    ``payload`` is the object's pose at the same instant (None without an object).
    """

    stamp_ns: int
    sample: MocapSample
    payload: ObjectPose | None = None


@dataclass(frozen=True)
class ClockTick:
    """The simulated clock reached ``stamp_ns``."""

    stamp_ns: int


Event = ValveSample | PoseSample | ClockTick


@dataclass
class HardwareCounters:
    """What happened so far, for diagnostics."""

    periods: int = 0
    valve_samples: int = 0
    pose_samples: int = 0
    dropouts: int = 0
    clock_ticks: int = 0


class HardwareSim:
    """The simulated arm, its valve gate and its clock, advanced in simulated time."""

    def __init__(
        self,
        arm: SimulatedArm,
        *,
        start_time_s: float = 1.0,
        clock_step_s: float = 0.5,
        state_rate_hz: float = 2.0,
        pose_rate_hz: float = 2.0,
        safety: SafetyMachine | None = None,
        max_pressure_kpa: float | None = None,
        effector: EffectorRules | None = None,
        payload: SimObject | None = None,
        log: LogFn | None = None,
    ) -> None:
        if arm.batch != 1:
            raise ConfigError(f"fake hardware simulates one arm, not a batch of {arm.batch}")
        periods = {"clock_step_s": clock_step_s}
        if state_rate_hz > 0:
            periods["state_rate_hz"] = 1.0 / state_rate_hz
        if pose_rate_hz > 0:
            periods["pose_rate_hz"] = 1.0 / pose_rate_hz
        for name, period in periods.items():
            if not (np.isfinite(period) and seconds_to_ns(period) > 0):
                raise ConfigError(f"{name} gives no usable period ({period} s)")
        if start_time_s < 0:
            raise ConfigError(f"start_time_s must not be negative, got {start_time_s}")
        self.arm = arm
        self.safety = safety
        self.effector = effector
        self.payload = payload
        self._log = log or (lambda _level, _text: None)
        self._device_effector = False
        limit = arm.config.max_pressure_kpa
        self._max_kpa = limit if max_pressure_kpa is None else min(limit, max_pressure_kpa)
        self.now_ns = seconds_to_ns(start_time_s)
        self._period_ns = {
            ClockTick: seconds_to_ns(clock_step_s),
            ValveSample: seconds_to_ns(periods["state_rate_hz"])
            if "state_rate_hz" in periods
            else 0,
            PoseSample: seconds_to_ns(periods["pose_rate_hz"]) if "pose_rate_hz" in periods else 0,
        }
        if safety is None:
            # Devices interface: the bridge publishes valve state, not us.
            self._period_ns[ValveSample] = 0
        self._due_ns = {
            kind: self.now_ns + period for kind, period in self._period_ns.items() if period
        }
        self._setpoint = np.zeros(N_CHANNELS)
        self._device_enabled = False
        self._gate = self._evaluate(self.now_ns)
        self.counters = HardwareCounters()

    # ----- pressures in
    def command(self, values: Sequence[float] | np.ndarray, frame_id: str = "") -> bool:
        """A pressure command at the current time; False when the gate rejected it."""
        return self._require_safety().command(values, self.now_s, frame_id)

    def set_setpoints(
        self, values_kpa: Sequence[float] | np.ndarray, enabled: bool, effector_on: bool = False
    ) -> None:
        """What the board's registers and outputs hold now (devices interface)."""
        values = np.asarray(values_kpa, dtype=float).reshape(N_CHANNELS)
        values = np.where(np.isfinite(values), values, 0.0)
        self._setpoint = np.clip(values, 0.0, self._max_kpa)
        self._device_enabled = bool(enabled)
        self._device_effector = bool(effector_on)

    # ----- the end effector and the object
    @property
    def effector_on(self) -> bool:
        """True while the end effector grips (the rules' command, or the board's output)."""
        if self.effector is not None:
            return self.effector.commanded_on
        return self._device_effector

    def grip(self, on: bool) -> tuple[bool, str]:
        """The ``effector`` service (topics interface): grip or release now; (False, why)."""
        if self.effector is None:
            raise ConfigError("this fake hardware's end effector is driven by its board")
        self.valve_sample()  # the gate now, followed by the rules
        result = self.effector.request(on)
        self._update_payload()
        return result

    def object_pose(self) -> ObjectPose | None:
        """The object's pose now (None without an object)."""
        payload = self.payload
        if payload is None:
            return None
        return ObjectPose(
            payload.position_m.copy(), payload.orientation_xyzw.copy(), payload.attached
        )

    def _update_payload(self) -> None:
        if self.payload is None:
            return
        tip = self.arm.tip_position_m[0]
        orientation = self.arm.tip_orientation_xyzw[0]
        event = self.payload.update(tip, orientation, self.effector_on)
        if event:
            self._log(logging.INFO, f"{event} at sim time {self.now_s:.3f} s")

    def _require_safety(self) -> SafetyMachine:
        if self.safety is None:
            raise ConfigError("this fake hardware takes its pressures from a device")
        return self.safety

    # ----- time
    @property
    def now_s(self) -> float:
        """Simulated time, seconds."""
        return self.now_ns / NS_PER_S

    def lockstep(
        self, values: Sequence[float] | np.ndarray, period_s: float, frame_id: str = ""
    ) -> tuple[bool, list[Event]]:
        """Apply one command (or keep the last valid one) and simulate one period."""
        accepted = self.command(values, frame_id)
        self.counters.periods += 1
        return accepted, self.advance_to(self.now_ns + seconds_to_ns(period_s), close=True)

    def advance_to(self, end_ns: int, *, close: bool = False) -> list[Event]:
        """Simulate up to ``end_ns``; return what is due on the way, in time order.

        ``close`` samples every stream at ``end_ns`` too (the clock last).
        """
        events: list[Event] = []
        end_ns = int(end_ns)
        while True:
            due = min(self._due_ns.values())
            instant = min(due, end_ns)
            if instant <= self.now_ns and not (close and instant == end_ns):
                if instant < self.now_ns:
                    raise ConfigError(f"time cannot go back from {self.now_ns} to {instant} ns")
                break
            if instant > self.now_ns:
                self._gate = self._evaluate(instant)
                self.arm.step(self._applied(), (instant - self.now_ns) / NS_PER_S)
                self.now_ns = instant
                self._update_payload()
            final = close and instant == end_ns
            kinds = [k for k, t in self._due_ns.items() if t == instant or final]
            # Clock last, so a listener that waits for the clock has seen the rest.
            for kind in sorted(kinds, key=lambda k: k is ClockTick):
                event = self._sample(kind, instant)
                if event is not None:
                    events.append(event)
                self._due_ns[kind] = instant + self._period_ns[kind]
            if instant >= end_ns:
                break
        return events

    # ----- readings
    def valve_sample(self) -> ValveSample:
        """The valve state now (after a service call, say); time does not move."""
        self._gate = self._evaluate(self.now_ns)
        return self._valve(self.now_ns)

    def _evaluate(self, instant_ns: int) -> SafetyOutput:
        if self.safety is None:
            enabled = self._device_enabled
            return SafetyOutput(
                setpoint_kpa=self._setpoint.copy() if enabled else np.zeros(N_CHANNELS),
                enabled=enabled,
                status=Status.OK if enabled else Status.VENTED_COMMAND,
                detail="board enabled" if enabled else "board enable coil off",
            )
        gate = self.safety.step(instant_ns / NS_PER_S)
        if self.effector is not None:
            self.effector.follow(gate)
        return gate

    def _applied(self) -> np.ndarray:
        return self._gate.setpoint_kpa

    def _valve(self, instant_ns: int) -> ValveSample:
        gate = self._gate
        return ValveSample(
            stamp_ns=instant_ns,
            commanded_kpa=gate.setpoint_kpa.copy(),
            measured_kpa=self.arm.measured_kpa[0].copy(),
            enabled=gate.enabled,
            status=int(gate.status),
            detail=gate.detail,
            effector=None if self.effector is None else self.effector.status(self.effector_on),
        )

    def _sample(self, kind: type, instant_ns: int) -> Event | None:
        counters = self.counters
        if kind is ClockTick:
            counters.clock_ticks += 1
            return ClockTick(instant_ns)
        if kind is ValveSample:
            counters.valve_samples += 1
            return self._valve(instant_ns)
        sample = self.arm.mocap_sample()
        counters.pose_samples += 1
        counters.dropouts += int(not sample.valid[0])
        return PoseSample(instant_ns, sample, self.object_pose())

    def disable(self, detail: str) -> None:
        """Vent and disable (the ``enable`` service with false, or shutdown)."""
        self._require_safety().disable(detail)

    def enable(self) -> None:
        """Enable the valves: vented until the next valid command."""
        self._require_safety().enable(self.now_s)

    def vent(self) -> None:
        """Vent every channel until the next valid command."""
        self._require_safety().vent()
