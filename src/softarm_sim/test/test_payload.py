"""The object the end effector picks up: attach, carry, release, fall; in HardwareSim too."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_common.geometry import quat_from_rotation_vector
from softarm_driver.valves.effector import EffectorConfig, EffectorRules
from softarm_driver.valves.safety import SafetyConfig, SafetyMachine, Status
from softarm_sim import SimulatedArm, SimulatorConfig
from softarm_sim.hardware import HardwareSim, PoseSample, ValveSample
from softarm_sim.payload import ObjectConfig, SimObject

DOWN = (0.0, -1.0, 0.0)  # the packaged mount's gravity in softarm_base
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])


def test_the_object_attaches_only_within_the_capture_radius_while_the_effector_is_on() -> None:
    thing = SimObject(ObjectConfig((0.1, 0.0, 0.3), capture_radius_m=0.02), DOWN)
    assert thing.update(np.array([0.1, 0.0, 0.3]), IDENTITY, False) == ""
    assert not thing.attached  # touching it with the effector off
    assert thing.update(np.array([0.1, 0.025, 0.3]), IDENTITY, True) == ""
    assert not thing.attached  # on, but 25 mm away
    event = thing.update(np.array([0.1, 0.015, 0.3]), IDENTITY, True)
    assert thing.attached and "picked up" in event and "15.0 mm from the tip" in event
    assert thing.pickups == 1


def test_the_object_moves_rigidly_with_the_tip_and_falls_straight_down_when_released() -> None:
    thing = SimObject(ObjectConfig((0.1, 0.0, 0.3)), DOWN)
    thing.update(np.array([0.1, 0.01, 0.3]), IDENTITY, True)  # 10 mm above it
    turn = quat_from_rotation_vector(np.array([0.0, 0.0, np.pi / 2]))  # tip turns about z
    thing.update(np.array([0.0, 0.1, 0.25]), turn, True)
    # The offset (0, -10 mm, 0) in the tip's frame, turned a quarter about z: (+10 mm, 0, 0).
    np.testing.assert_allclose(thing.position_m, [0.01, 0.1, 0.25], atol=1e-12)
    np.testing.assert_allclose(thing.orientation_xyzw, turn, atol=1e-12)
    event = thing.update(np.array([0.0, 0.1, 0.25]), turn, False)
    assert not thing.attached and "released" in event and thing.drops == 1
    # Straight down (-y) to the height it was picked up from (y = 0): x and z are kept.
    np.testing.assert_allclose(thing.position_m, [0.01, 0.0, 0.25], atol=1e-12)
    thing.update(np.array([0.0, 0.3, 0.0]), IDENTITY, False)  # the tip goes; it stays
    np.testing.assert_allclose(thing.position_m, [0.01, 0.0, 0.25], atol=1e-12)


def test_a_table_plane_and_another_mount_set_where_it_lands() -> None:
    config = ObjectConfig((0.0, 0.0, 0.3), rest="table", table_height_m=-0.05)
    thing = SimObject(config, (0.0, 0.0, -2.0))  # gravity along -z, not normalised
    thing.update(np.array([0.0, 0.0, 0.3]), IDENTITY, True)
    thing.update(np.array([0.04, 0.02, 0.2]), IDENTITY, True)
    thing.update(np.array([0.04, 0.02, 0.2]), IDENTITY, False)
    np.testing.assert_allclose(thing.position_m, [0.04, 0.02, -0.05], atol=1e-12)
    assert thing.height_m == pytest.approx(-0.05)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(position_m=(0.0, 0.0)), "object_position_m"),
        (dict(position_m=(0.0, float("nan"), 0.0)), "object_position_m"),
        (dict(position_m=(0.0, 0.0, 0.0), capture_radius_m=0.0), "capture_radius_m"),
        (dict(position_m=(0.0, 0.0, 0.0), rest="floor"), "object_rest 'floor'"),
    ],
)
def test_an_unusable_object_is_refused(kwargs: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        ObjectConfig(**kwargs)


def lockstep_sim(rule: str = "release", **safety: float) -> tuple[HardwareSim, list]:
    """A lock-step HardwareSim with a suction cup and an object at the resting tip."""
    arm = SimulatedArm(SimulatorConfig.default(), seed=0)
    lines: list = []
    rules = EffectorRules(EffectorConfig("suction", rule), lambda *line: lines.append(line))
    tip = arm.tip_position_m[0].copy()
    sim = HardwareSim(
        arm,
        safety=SafetyMachine(SafetyConfig(**safety), enabled=True),
        effector=rules,
        payload=SimObject(ObjectConfig(tuple(tip + np.array([0.0, 0.005, 0.0]))), DOWN),
        log=lambda *line: lines.append(line),
    )
    return sim, lines


def test_hardware_sim_picks_up_carries_and_drops_the_object_where_released() -> None:
    sim, lines = lockstep_sim()
    assert sim.grip(True)[0] and sim.payload.attached  # taken at once, at the resting tip
    pickup = sim.object_pose().position_m
    _, events = sim.lockstep([100, 0, 0, 100, 0, 0], 3.0)
    carried = [e.payload for e in events if isinstance(e, PoseSample)]
    assert carried and all(p.attached for p in carried)
    tip = sim.arm.tip_position_m[0]
    assert np.linalg.norm(carried[-1].position_m - tip) == pytest.approx(0.005, abs=1e-9)
    assert np.linalg.norm(tip - pickup) > 0.04  # it went somewhere
    states = [e.effector for e in events if isinstance(e, ValveSample)]
    assert all(s.commanded_on and s.output_on for s in states)
    assert sim.grip(False)[0] and not sim.payload.attached
    landed = sim.object_pose().position_m
    np.testing.assert_allclose(landed[[0, 2]], carried[-1].position_m[[0, 2]])
    assert landed[1] == pytest.approx(pickup[1])  # down to the height it came from
    _, events = sim.lockstep([0, 0, 0, 0, 0, 0], 3.0)  # the arm goes back; the object stays
    np.testing.assert_allclose(
        [e.payload.position_m for e in events if isinstance(e, PoseSample)][-1], landed
    )
    assert any("picked up" in text for _, text in lines)
    assert any("released at" in text for _, text in lines)


@pytest.mark.parametrize("rule", ["release", "hold"])
def test_hardware_sim_applies_the_fault_rule_on_its_watchdog(rule: str) -> None:
    sim, _ = lockstep_sim(rule, command_timeout_s=4.0)
    sim.grip(True)
    sim.lockstep([100, 0, 0, 100, 0, 0], 3.0)
    _, events = sim.lockstep([float("nan")] * 6, 3.0)  # rejected: the watchdog trips
    last = [e for e in events if isinstance(e, ValveSample)][-1]
    assert last.status == Status.VENTED_WATCHDOG
    assert last.effector.commanded_on is (rule == "hold")
    assert sim.payload.attached is (rule == "hold")
    ok, why = sim.grip(True)
    assert not ok and "call enable first" in why
