"""The end effector's rules, without ROS: who may grip, and what a vent does to the grip.

The arm carries a suction cup or a magnet on one digital output of the valve board
(``registers.EffectorOutput``). ``EffectorRules`` decides what that output is asked
to be, and is shared by the valve bridge (``bridge.BridgeCore``) and the simulated
hardware (``softarm_sim.hardware``), so both answer the ``effector`` service alike:

- nothing is gripped with ``effector_kind`` ``none`` (no output is configured);
- a grip is refused while the valves are not enabled: the arm is limp and nobody
  has taken charge of it; a release is always taken, so that after a vent under the
  ``hold`` rule a person can still let go;
- when the valves vent (a vent or disable request, the watchdog, a device fault, an
  e-stop, shutdown) while gripping, ``effector_on_fault`` decides: ``release`` turns
  the output off, ``hold`` keeps it on; either way the transition is logged (WARN,
  or ERROR for a device fault or e-stop) with the vent's reason;
- the output read back from the board must be what was written: a mismatch is a
  device fault (the bridge vents, then this rule applies).

Every user request is logged at INFO.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

from softarm_common.errors import ConfigError
from softarm_driver.valves.registers import EffectorOutput
from softarm_driver.valves.safety import SafetyOutput, Status

#: What the tip carries: nothing, a suction cup, a magnet.
EFFECTOR_KINDS = ("none", "suction", "magnet")
#: What a vent does to a grip: let go, or keep gripping.
FAULT_RULES = ("release", "hold")

#: Log callback: (``logging`` level, message).
LogFn = Callable[[int, str], None]


@dataclass(frozen=True)
class EffectorConfig:
    """The end effector; each field is a parameter of the same name (``effector_*``)."""

    #: ``none``, ``suction`` or ``magnet`` (``effector_kind``).
    kind: str = "none"
    #: What a vent, fault, watchdog or shutdown does to a grip (``effector_on_fault``).
    on_fault: str = "release"
    #: Where the board's output is (``effector_output``, ``effector_address``,
    #: ``effector_on_value``).
    output: EffectorOutput = field(default_factory=EffectorOutput)

    def __post_init__(self) -> None:
        if self.kind not in EFFECTOR_KINDS:
            raise ConfigError(
                f"effector_kind {self.kind!r}: use one of {', '.join(EFFECTOR_KINDS)}"
            )
        if self.on_fault not in FAULT_RULES:
            raise ConfigError(
                f"effector_on_fault {self.on_fault!r}: use one of {', '.join(FAULT_RULES)}"
            )

    @property
    def present(self) -> bool:
        """True when an end effector is fitted (``kind`` is not ``none``)."""
        return self.kind != "none"

    @property
    def holds_on_fault(self) -> bool:
        """True when a vent keeps the grip (``on_fault`` ``hold``)."""
        return self.on_fault == "hold"

    def describe(self) -> str:
        """One line for a start-up log."""
        if not self.present:
            return "no end effector"
        return f"{self.kind} on {self.output.where()}, {self.on_fault} on a vent"


@dataclass(frozen=True)
class EffectorStatus:
    """What ``effector_state`` reports (``output_on`` is None when not read back)."""

    kind: str
    commanded_on: bool
    output_on: bool | None
    fault_rule: str
    detail: str


class EffectorRules:
    """The commanded state of the end effector, from requests and vents."""

    def __init__(self, config: EffectorConfig, log: LogFn | None = None) -> None:
        self.config = config
        self._log = log or (lambda level, text: logging.getLogger("effector").log(level, text))
        self.commanded_on = False
        self._valves_enabled = False
        self.detail = "released" if config.present else "no end effector (effector_kind none)"
        #: Grips and releases taken, requests refused, vents that released or held a grip.
        self.grips = 0
        self.releases = 0
        self.refused = 0
        self.fault_releases = 0
        self.fault_holds = 0

    def follow(self, output: SafetyOutput) -> None:
        """Take the valves' latest state; if they just vented, apply the fault rule."""
        vented = self._valves_enabled and not output.enabled
        self._valves_enabled = output.enabled
        if vented:
            fault = output.status in (Status.DEVICE_ERROR, Status.ESTOP)
            self._vented(f"{output.status.name}: {output.detail}", fault=fault)

    def request(self, on: bool) -> tuple[bool, str]:
        """A user's grip (``on``) or release; (False, why) when refused.

        A grip needs the valves enabled as of the last ``follow``.
        """
        kind = self.config.kind
        if not self.config.present:
            return self._refuse(
                "refused: no end effector is fitted (effector_kind none): set effector_kind "
                "to suction or magnet"
            )
        if on and not self._valves_enabled:
            return self._refuse(
                f"refused: not gripping with the valves vented: call enable first ({kind})"
            )
        if on:
            self.grips += 1
            self.detail = f"{kind} on: gripping on request"
        else:
            self.releases += 1
            self.detail = f"{kind} off: released on request"
        self.commanded_on = bool(on)
        self._log(logging.INFO, f"effector {self.detail}")
        return True, self.detail

    def _vented(self, reason: str, *, fault: bool) -> None:
        """The valves just vented for ``reason``; apply the fault rule to a grip.

        ``fault`` (a device fault or an e-stop) logs at ERROR, any other vent at WARN.
        """
        if not self.commanded_on:
            return
        kind, rule = self.config.kind, self.config.on_fault
        if self.config.holds_on_fault:
            self.fault_holds += 1
            self.detail = (
                f"{kind} on: still gripping through a vent (effector_on_fault hold): {reason}"
            )
        else:
            self.fault_releases += 1
            self.commanded_on = False
            self.detail = f"{kind} off: released by a vent (effector_on_fault {rule}): {reason}"
        self._log(logging.ERROR if fault else logging.WARNING, f"effector {self.detail}")

    def status(self, output_on: bool | None, problem: str = "") -> EffectorStatus:
        """The state to publish, with ``output_on`` as read back and any ``problem`` first."""
        detail = f"{problem}; {self.detail}" if problem else self.detail
        return EffectorStatus(
            kind=self.config.kind,
            commanded_on=self.commanded_on,
            output_on=output_on,
            fault_rule=self.config.on_fault,
            detail=detail,
        )

    def counters(self) -> dict[str, object]:
        """The effector's counters and state, for diagnostics."""
        return {
            "effector_kind": self.config.kind,
            "effector_fault_rule": self.config.on_fault,
            "effector_commanded_on": self.commanded_on,
            "effector_grips": self.grips,
            "effector_releases": self.releases,
            "effector_refused": self.refused,
            "effector_fault_releases": self.fault_releases,
            "effector_fault_holds": self.fault_holds,
            "effector_detail": self.detail,
        }

    def _refuse(self, message: str) -> tuple[bool, str]:
        self.refused += 1
        self._log(logging.WARNING, f"effector request {message}")
        return False, message
