"""The valve bridge's decisions, without ROS: safety, link watching, board checks, clocks.

``BridgeCore`` joins a ``SafetyMachine`` and a ``ValveLink`` and holds every
rule that needs both, so the node around it is plumbing and tests can drive it
with injected clocks:

- the watchdog and the slew limit run on a steady clock, plus the node's clock
  when the arm is simulated (``BridgeConfig.simulated``: a fault if either says
  so); a simulated bridge neither enables nor takes a command before its clock
  has started;
- a command whose stamp is more than ``max_command_age_s`` old (or ahead) on the
  node's clock is rejected and counted, and does not feed the watchdog, so a
  replayed recording cannot drive the valves;
- a link worker that died or stopped completing cycles is a device fault:
  vented through a connection of its own, then a dead one is restarted and a
  stuck one replaced by a new worker on a new connection (refused, and said so,
  while ``MAX_BLOCKED_WORKERS`` replaced ones are still blocked: the valves then
  stay vented); the link in turn vents on its own when the bridge stops deciding
  (``watch_caller``);
- the board is believed only while it agrees: a measured pressure above
  ``max_pressure_kpa + pressure_tolerance_kpa``, or further than
  ``pressure_tolerance_kpa`` from what was written for longer than
  ``pressure_settle_s``, is a device fault;
- every safety transition is logged, WARN or ERROR, with the reason that
  ``detail`` carries;
- the end effector (``effector.EffectorRules``) grips only while the valves are
  enabled; when they vent, its fault rule releases or holds the grip; its output
  read back from the board must be what the cycle wrote, or it is a device fault.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from softarm_common.channels import CHANNEL_NAMES
from softarm_common.errors import ConfigError
from softarm_driver.valves.effector import EffectorConfig, EffectorRules, EffectorStatus
from softarm_driver.valves.link import MAX_BLOCKED_WORKERS, Readback, ValveLink
from softarm_driver.valves.safety import SafetyMachine, SafetyOutput, Status

#: A reading older than this many link periods is not believed (nor shown), unless the
#: link may take longer for a cycle without being stuck (``ValveLink.stale_after_s``).
STALE_PERIODS = 5

#: Log callback: (``logging`` level, message).
LogFn = Callable[[int, str], None]


@dataclass(frozen=True)
class BridgeConfig:
    """The bridge's own rules; each is a valve_bridge parameter of the same name."""

    #: Oldest (and furthest ahead) a command's stamp may be on the node clock, s.
    max_command_age_s: float = 2.0
    #: Take commands stamped 0 (no stamp): their age is unknown; counted as ``unstamped``.
    accept_unstamped_commands: bool = True
    #: How far a measured pressure may be from what was written, kPa.
    pressure_tolerance_kpa: float = 25.0
    #: How long a measured pressure may stay further than the tolerance, s.
    pressure_settle_s: float = 2.0
    #: The node runs on simulated time (``use_sim_time``).
    simulated: bool = False

    def __post_init__(self) -> None:
        for name in ("max_command_age_s", "pressure_tolerance_kpa", "pressure_settle_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be positive and finite, got {value}")


class BridgeCore:
    """What the valve bridge applies, and why, at every command, request and tick."""

    def __init__(
        self,
        safety: SafetyMachine,
        link: ValveLink,
        config: BridgeConfig,
        *,
        where: str,
        node_clock_s: Callable[[], float],
        steady_clock_s: Callable[[], float] = time.monotonic,
        log: LogFn | None = None,
        start_enabled: bool = False,
        effector: EffectorConfig | None = None,
    ) -> None:
        self.safety = safety
        self.link = link
        self.config = config
        self.where = where
        self._node_s = node_clock_s
        self._steady_s = steady_clock_s
        self._log = log or (lambda level, text: logging.getLogger("valve_bridge").log(level, text))
        self._enable_on_connect = start_enabled
        self._seen_faults = 0
        self._seen_drops = 0
        self._seen_reconnects = 0
        self._seen_traceback = ""
        self._pressure_fault = False
        self._far_since: float | None = None
        self._logged: tuple[Status, bool, str] | None = None
        self._stopping = False
        self.effector = EffectorRules(effector or EffectorConfig(), self._log)
        self._effector_problem = ""
        #: Commands taken without a stamp, and the last stamp rejection's reason.
        self.unstamped = 0
        self.last_stamp_rejection = ""
        self._step()
        self._log_transition(self.output)

    # ----- clocks
    def clock_started(self) -> bool:
        """False while a simulated node has not received a clock yet (its time is 0)."""
        return not self.config.simulated or self._node_s() > 0.0

    def _clocks(self) -> tuple[float, float | None]:
        """(steady, arm) times for the safety machine; arm only when simulated."""
        return self._steady_s(), (self._node_s() if self.config.simulated else None)

    # ----- inputs
    def command(self, values: Sequence[float], stamp_s: float, frame_id: str = "") -> bool:
        """Take a pressure command stamped ``stamp_s`` (node clock); False if rejected."""
        if not self.clock_started():
            return self.safety.reject(
                "clock_not_started", "use_sim_time is set and no /clock has arrived yet"
            )
        node_s = self._node_s()
        if stamp_s == 0.0:
            if not self.config.accept_unstamped_commands:
                return self._reject_stamp(
                    "stale_stamp", "unstamped (stamp 0) and accept_unstamped_commands is false"
                )
            self.unstamped += 1
        else:
            age = node_s - stamp_s
            limit = self.config.max_command_age_s
            if age > limit:
                return self._reject_stamp(
                    "stale_stamp",
                    f"stamp {stamp_s:.3f} s is {age:.3f} s old (max_command_age_s={limit}): "
                    "a replayed or delayed command never actuates",
                )
            if age < -limit:
                return self._reject_stamp(
                    "future_stamp",
                    f"stamp {stamp_s:.3f} s is {-age:.3f} s ahead of this node's clock "
                    f"(max_command_age_s={limit}): the publisher's clock is not ours",
                )
        steady_s, arm_s = self._clocks()
        if not self.safety.command(values, steady_s, frame_id, arm_s=arm_s):
            return False
        self.tick()
        return True

    def enable(self) -> tuple[bool, str]:
        """Enable on request; (False, why) while the clock or the board is not there."""
        self._watch_link()
        if not self.clock_started():
            return False, "not enabled: use_sim_time is set and /clock has not started"
        if not self.link.connected:
            return False, f"not enabled: board not connected ({self.link.last_error})"
        self.safety.enable(self._steady_s())
        self.tick()
        return True, "enabled: valves follow the next command"

    def disable(self, detail: str = "disabled on request: call enable to resume") -> str:
        """Vent and disable."""
        self.safety.disable(detail)
        self.tick()
        return "disabled: vented until enable"

    def vent(self, detail: str = "vented on request: call enable to resume") -> str:
        """Vent and latch until ``enable``."""
        self.safety.vent(detail)
        self.tick()
        return "vented: latched until enable"

    def grip(self, on: bool) -> tuple[bool, str]:
        """The ``effector`` service: grip (``on``) or release; (False, why) when refused."""
        self.tick()
        result = self.effector.request(on)
        self.tick()
        return result

    def effector_status(self) -> EffectorStatus:
        """What ``effector_state`` reports: the commanded state and the output read back."""
        readback = self.fresh_readback()
        raw = None if readback is None else readback.effector_raw
        output_on = None if raw is None else self.effector.config.output.decode(raw)
        problem = self._effector_problem
        if raw is None and self.effector.config.present:
            problem = problem or "output not read back (board not connected)"
        return self.effector.status(output_on, problem)

    # ----- the periodic decision
    def tick(self) -> SafetyOutput:
        """Watch the link and the board, step the safety machine, submit, log a transition."""
        self._watch_link()
        self._check_pressures()
        self._check_effector()
        self._step()
        if not self._submit():
            # A fault arrived while deciding: handle it and submit the vent.
            self._watch_link()
            self._step()
            self._submit()
        self._log_transition(self.output)
        return self.output

    def _step(self) -> None:
        """Step the safety machine; a vent since the last step applies the effector's rule."""
        self.output = self.safety.step(*self._clocks())
        self.effector.follow(self.output)

    def _submit(self) -> bool:
        output = self.output
        return self.link.submit(
            output.setpoint_kpa, output.enabled, self._seen_faults, self.effector.commanded_on
        )

    def detail(self) -> str:
        """The status detail, with what the operator must know about rejected commands."""
        detail = self.output.detail
        if not self.clock_started():
            detail = "waiting for /clock (use_sim_time): not enabling, commands rejected"
        stamped = self.safety.rejected["stale_stamp"] + self.safety.rejected["future_stamp"]
        if stamped:
            detail += (
                f"; {stamped} command(s) rejected for their stamp "
                f"(last: {self.last_stamp_rejection})"
            )
        return detail

    def fresh_readback(self) -> Readback | None:
        """The link's latest reading if it is recent enough to believe, else None."""
        readback = self.link.readback()
        # A slow board (a long cycle, not a stuck one) must not switch the checks off.
        bound = max(STALE_PERIODS * self.link.period_s, self.link.stale_after_s)
        if readback is None or time.monotonic() - readback.monotonic_s >= bound:
            return None
        return readback

    def counters(self) -> dict[str, object]:
        """Diagnostics values beyond the safety machine's counters."""
        age = self.link.last_cycle_age_s()
        return {
            "link_alive": self.link.alive,
            "last_cycle_age_s": "none" if age is None else f"{age:.3f}",
            "link_restarts": self.link.restarts,
            "link_replacements": self.link.replacements,
            "link_blocked_workers": self.link.blocked_workers,
            "unstamped": self.unstamped,
            "clock_started": self.clock_started(),
            "last_stamp_rejection": self.last_stamp_rejection,
            **self.effector.counters(),
        }

    def shutdown(self) -> bool:
        """Vent and stop the link; True if the board confirmed the vent."""
        self._stopping = True
        self.safety.disable("vented on shutdown")
        self._step()
        vented = self.link.stop_and_vent()
        self.output = self.safety.step(*self._clocks())
        return vented

    # ----- internals
    def _reject_stamp(self, reason: str, message: str) -> bool:
        self.last_stamp_rejection = message
        return self.safety.reject(reason, message)

    def _watch_link(self) -> None:
        """Turn what the link did (or failed to do) since the last look into safety events."""
        if self._stopping:
            return
        link = self.link
        if not link.alive:
            message = (
                f"{self.where}: the link thread ended unexpectedly (last error: "
                f"{link.last_error or 'none'}); restarted"
            )
            link.declare_fault(message)
            self._log(logging.ERROR, f"DEVICE_ERROR: {message}")
            self._emergency_vent()
            link.restart()
        else:
            age = link.last_cycle_age_s()
            if link.connected and age is not None and age > link.stale_after_s:
                blocked = link.blocked_workers
                replaceable = blocked < MAX_BLOCKED_WORKERS
                if replaceable:
                    outcome = "replaced by a new worker on a new connection"
                else:
                    outcome = (
                        f"not replaced: {blocked} workers replaced before are still blocked "
                        f"(at most {MAX_BLOCKED_WORKERS}), so the valves stay vented until "
                        "its request returns or the bridge restarts"
                    )
                message = (
                    f"{self.where}: link stuck: no complete write/read cycle for {age:.2f} s "
                    f"(bound {link.stale_after_s:.2f} s); {outcome}"
                )
                link.declare_fault(message)
                self._log(logging.ERROR, f"DEVICE_ERROR: {message}")
                self._emergency_vent()
                if replaceable:
                    link.replace()
        generation, drops = link.fault_generation, link.board_drops
        connected = link.connected
        if drops != self._seen_drops:
            self.safety.estop(f"board cleared its enable coil ({self.where})")
        elif generation != self._seen_faults:
            self.safety.device_fault(link.last_error)
            trace = link.last_traceback
            if trace and trace != self._seen_traceback:
                self._seen_traceback = trace
                self._log(
                    logging.ERROR,
                    f"DEVICE_ERROR: unexpected exception in the link thread, vented and "
                    f"reconnecting: {link.last_error}\n{trace}",
                )
        elif self.safety.enabled and not connected:
            self.safety.device_fault(f"board not connected: {link.last_error}")
        self._seen_faults, self._seen_drops = generation, drops
        if link.reconnects != self._seen_reconnects:
            self._seen_reconnects = link.reconnects
            if link.reconnects > 1:
                self._log(
                    logging.WARNING,
                    f"reconnected to {self.where} (reconnection {link.reconnects - 1}); "
                    "vented until enable",
                )
        if connected and self._enable_on_connect and self.clock_started():
            self._enable_on_connect = False
            self.safety.enable(self._steady_s())

    def _emergency_vent(self) -> None:
        if self.link.emergency_vent():
            self._log(logging.WARNING, f"emergency vent of {self.where} confirmed")
        else:
            self._log(
                logging.ERROR,
                f"emergency vent of {self.where} failed ({self.link.last_error}): "
                "the board's own communication watchdog must vent it",
            )

    def _check_pressures(self) -> None:
        """Fault when the board's sensors disagree with what it was told."""
        readback = self.fresh_readback()
        if readback is None:
            self._far_since = None
            return
        measured = readback.measured_kpa
        written = readback.written_kpa
        valid = ~np.isnan(measured)
        tolerance = self.config.pressure_tolerance_kpa
        ceiling = self.safety.config.max_pressure_kpa + tolerance
        # A NaN compares false, so the channels without a reading never count.
        over = valid & (measured > ceiling)
        far = valid & (np.abs(measured - written) > tolerance)
        problem = ""
        if over.any():
            problem = (
                "board reports overpressure: "
                + _channels(measured, over)
                + f" above max_pressure_kpa + pressure_tolerance_kpa = {ceiling:g} kPa"
            )
        elif far.any():
            if self._far_since is None:
                self._far_since = readback.monotonic_s
            elapsed = readback.monotonic_s - self._far_since
            if elapsed > self.config.pressure_settle_s:
                problem = (
                    "board's sensors disagree with its setpoints: measured "
                    + _channels(measured, far)
                    + f" against {_channels(written, far)} written, for {elapsed:.2f} s "
                    f"(pressure_tolerance_kpa={tolerance:g}, "
                    f"pressure_settle_s={self.config.pressure_settle_s:g})"
                )
        else:
            self._far_since = None
        if problem and (not self._pressure_fault or self.safety.enabled):
            # Latched: once per episode, and again if someone enables while it lasts.
            self.safety.device_fault(f"{self.where}: {problem}")
        self._pressure_fault = bool(problem)

    def _check_effector(self) -> None:
        """Fault when the effector's output read back is not what the cycle wrote."""
        readback = self.fresh_readback()
        if readback is None or readback.effector_written is None or readback.effector_raw is None:
            self._effector_problem = ""
            return
        output = self.effector.config.output
        read = output.decode(readback.effector_raw)
        problem = ""
        if read is not readback.effector_written:
            problem = (
                f"effector output mismatch: wrote {'on' if readback.effector_written else 'off'} "
                f"to {output.where()}, read back {readback.effector_raw}"
            )
        if problem and (problem != self._effector_problem or self.safety.enabled):
            # Logged at ERROR as the DEVICE_ERROR transition, with this reason.
            self.safety.device_fault(f"{self.where}: {problem}")
        self._effector_problem = problem

    def _log_transition(self, output: SafetyOutput) -> None:
        key = (output.status, output.enabled, "" if output.status is Status.OK else output.detail)
        if key == self._logged:
            return
        first = self._logged is None
        self._logged = key
        if first:
            return  # the state at start is not a transition (the start-up line says it)
        level = (
            logging.ERROR
            if output.status in (Status.DEVICE_ERROR, Status.ESTOP)
            else (logging.WARNING)
        )
        state = "enabled" if output.enabled else "vented"
        self._log(level, f"{output.status.name} ({state}): {output.detail}")


def _channels(values: np.ndarray, mask: np.ndarray) -> str:
    """'s1_a=600.0 kPa, s1_b=...' for the channels in ``mask``."""
    return ", ".join(f"{CHANNEL_NAMES[i]}={values[i]:.1f} kPa" for i in np.flatnonzero(mask))
