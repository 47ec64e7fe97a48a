"""The end effector without a board: its output's encoding and its rules on vents."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_driver.valves.effector import EffectorConfig, EffectorRules
from softarm_driver.valves.registers import EffectorOutput, RegisterMap
from softarm_driver.valves.safety import SafetyOutput, Status


def test_a_coil_is_one_or_zero_and_a_register_its_on_value_or_zero() -> None:
    coil = EffectorOutput("coil", 7)
    assert (coil.encode(True), coil.encode(False)) == (1, 0)
    assert (coil.decode(1), coil.decode(0)) == (True, False)
    register = EffectorOutput("register", 30, on_value=0x00FF)
    assert (register.encode(True), register.encode(False)) == (0x00FF, 0)
    assert (register.decode(0x00FF), register.decode(0)) == (True, False)
    assert register.decode(1) is None  # neither on nor off: the caller's fault
    assert register.decode(0xFF00) is None


@pytest.mark.parametrize(
    ("output", "message"),
    [
        (dict(target="relay"), "use one of coil, register"),
        (dict(target="register", address=1, on_value=0), "0 is off"),
        (dict(address=70000), "effector_address 70000"),
    ],
)
def test_an_unusable_output_is_refused(output: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        EffectorOutput(**output)


def test_an_output_on_the_valves_own_addresses_is_refused() -> None:
    board = RegisterMap(enable_coil=4, setpoint_address=10)
    with pytest.raises(ConfigError, match="is the enable coil"):
        board.check_effector(EffectorOutput("coil", 4))
    for address in (10, 15):
        with pytest.raises(ConfigError, match="setpoint registers"):
            board.check_effector(EffectorOutput("register", address))
    board.check_effector(EffectorOutput("register", 4))  # a register 4 is not coil 4
    board.check_effector(EffectorOutput("register", 16))
    board.check_effector(EffectorOutput("coil", 10))


def test_unknown_kinds_and_rules_are_refused() -> None:
    with pytest.raises(ConfigError, match="effector_kind 'gripper'"):
        EffectorConfig(kind="gripper")
    with pytest.raises(ConfigError, match="effector_on_fault 'drop'"):
        EffectorConfig(kind="magnet", on_fault="drop")


def gate(enabled: bool, status: Status = Status.OK, detail: str = "") -> SafetyOutput:
    return SafetyOutput(np.zeros(6), enabled, status, detail)


class Rules:
    """EffectorRules with a log the test reads, following enabled valves."""

    def __init__(self, kind: str = "magnet", rule: str = "release") -> None:
        self.lines: list[tuple[int, str]] = []
        self.rules = EffectorRules(
            EffectorConfig(kind, rule), lambda level, text: self.lines.append((level, text))
        )
        self.rules.follow(gate(True))

    def levels(self) -> list[int]:
        return [level for level, _ in self.lines]


def test_requests_are_taken_refused_and_logged() -> None:
    r = Rules()
    assert r.rules.request(True) == (True, "magnet on: gripping on request")
    assert r.rules.commanded_on
    r.rules.follow(gate(False, Status.VENTED_COMMAND, "vented on request"))
    ok, why = r.rules.request(True)
    assert not ok and "call enable first" in why
    assert r.rules.request(False)[0] and not r.rules.commanded_on  # letting go: always
    none = Rules(kind="none")
    ok, why = none.rules.request(False)
    assert not ok and "effector_kind none" in why
    assert r.levels() == [logging.INFO, logging.WARNING, logging.WARNING, logging.INFO]
    assert r.rules.counters()["effector_refused"] == 1


@pytest.mark.parametrize(
    ("status", "level"),
    [
        (Status.VENTED_WATCHDOG, logging.WARNING),
        (Status.VENTED_COMMAND, logging.WARNING),
        (Status.DEVICE_ERROR, logging.ERROR),
        (Status.ESTOP, logging.ERROR),
    ],
)
@pytest.mark.parametrize("rule", ["release", "hold"])
def test_a_vent_applies_the_fault_rule_with_its_reason(
    status: Status, level: int, rule: str
) -> None:
    r = Rules(rule=rule)
    r.rules.request(True)
    r.rules.follow(gate(False, status, "the reason"))
    assert r.rules.commanded_on is (rule == "hold")
    last_level, last = r.lines[-1]
    assert last_level == level
    assert f"(effector_on_fault {rule}): {status.name}: the reason" in last
    assert r.rules.status(output_on=None).detail == last.removeprefix("effector ")
    # Only the transition counts: staying vented changes nothing more.
    r.rules.follow(gate(False, status, "the reason"))
    assert len(r.lines) == 2


def test_a_vent_without_a_grip_says_nothing() -> None:
    r = Rules()
    r.rules.follow(gate(False, Status.VENTED_WATCHDOG, "watchdog"))
    assert r.lines == [] and not r.rules.commanded_on
