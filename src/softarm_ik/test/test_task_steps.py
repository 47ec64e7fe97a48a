"""Tasks without ROS: task files, the step machine, following a body."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_ik.control.trajectories import Workspace
from softarm_ik.tasks.follow import FollowFilter
from softarm_ik.tasks.machine import ACTING, DONE, MOVING, STOPPED, WAITING, TaskRun
from softarm_ik.tasks.report import report_markdown
from softarm_ik.tasks.taskfile import find_task, load_task, parse_task

PACKAGED = Path(__file__).resolve().parents[1] / "config" / "tasks"


def flat_workspace() -> Workspace:
    """A flat sheet at z = 0.3 m, 0.2 m across in x and y."""
    g = np.linspace(-0.1, 0.1, 11)
    x, y = np.meshgrid(g, g)
    points = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 0.3)])
    return Workspace.from_positions(points, coverage=1.0)


def run_of(data: dict, **kwargs) -> TaskRun:
    workspace = flat_workspace()
    follow = FollowFilter(workspace, max_step_m=0.01, dead_band_m=0.002)
    return TaskRun(parse_task(data, "t.yaml"), workspace, follow, **kwargs)


def test_packaged_tasks_load() -> None:
    for name in ("pick_and_place", "handover"):
        task = load_task(find_task(name, PACKAGED))
        assert task.name == name
    assert load_task(find_task("handover", PACKAGED)).bodies == ("hand",)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ([1, 2], "t.yaml: a task file is a mapping"),
        ({"steps": []}, "'steps' must be a non-empty list"),
        ({"steps": [{"target": [0, 0, 0.3]}], "colour": 1}, "unknown key(s) colour"),
        ({"steps": [{"name": "a"}]}, "step 1 (a): give exactly one of target"),
        (
            {"steps": [{"target": [0, 0, 0.3], "follow": "hand"}]},
            "give exactly one of target, relative_to, follow (got target, follow)",
        ),
        ({"steps": [{"target": [0, 0]}]}, "step 1 (step_1): target must be [x, y, z]"),
        ({"steps": [{"target": [0, 0, 300]}]}, "metres, not mm?"),
        ({"steps": [{"target": [0, 0, 0.3]}, {"target": [0, 0, 0.3], "dwell": 0}]}, "step 2"),
        ({"steps": [{"target": [0, 0, 0.3], "action": "squeeze"}]}, "action is 'squeeze'"),
        ({"steps": [{"target": [0, 0, 0.3], "offset": [0, 0, 0]}]}, "'offset' goes with"),
        ({"steps": [{"follow": ""}]}, "follow names a tracked body"),
        ({"on_stop": "drop", "steps": [{"target": [0, 0, 0.3]}]}, "on_stop is 'drop'"),
        ({"steps": [{"name": "a", "target": [0, 0, 0.3]}] * 2}, "two steps are named 'a'"),
    ],
)
def test_bad_task_files_say_which_file_and_step(data: object, message: str) -> None:
    with pytest.raises(ConfigError, match=r"^t\.yaml") as error:
        parse_task(data, "t.yaml")
    assert message in str(error.value)


def test_a_missing_or_broken_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="packaged tasks: handover, pick_and_place"):
        find_task("nosuch", PACKAGED)
    bad = tmp_path / "bad.yaml"
    bad.write_text("steps: [\n")
    with pytest.raises(ConfigError, match=f"{bad}: not valid YAML"):
        load_task(bad)


def walk(run: TaskRun, periods: int, measured_offset=(0.0, 0.0, 0.001), resolve=None):
    """Feed ``periods`` controller states aimed at the machine's target, measured near it."""
    resolve = resolve or (lambda _name: None)
    notices = []
    for _ in range(periods):
        target = run.target_m
        notices += run.on_state(target, target + np.asarray(measured_offset), resolve)
    return notices


def test_steps_dwell_then_act_then_move_on() -> None:
    run = run_of(
        {
            "steps": [
                {"name": "a", "target": [0.05, 0.0, 0.3], "dwell": 2, "action": "grip"},
                {"name": "b", "target": [-0.05, 0.0, 0.3], "dwell": 1},
            ]
        }
    )
    run.start(lambda _n: None)
    assert run.phase == MOVING and np.allclose(run.target_m, [0.05, 0.0, 0.3])
    # The first state is aimed at the target but measures what came before: not counted.
    walk(run, 2)
    assert run.result.periods == 1 and run.phase == MOVING
    walk(run, 1)
    assert run.phase == ACTING and run.pending_action == "grip"
    walk(run, 3)  # the controller holds the target while the effector acts
    assert run.result.periods == 2 and run.index == 0
    run.action_done(True, "gripped", lambda _n: None)
    assert run.gripping and run.index == 1 and np.allclose(run.target_m, [-0.05, 0.0, 0.3])
    # A state still aimed at the old target does not count for the new step.
    walk(run, 1)
    assert run.result.periods == 0
    walk(run, 1)
    assert run.phase == DONE
    assert [round(r.error_mm, 3) for r in run.results] == [1.0, 1.0]
    report = report_markdown(run, [])
    assert "| 1 | a |" in report and "grip: ok (gripped)" in report and "done" in report


def test_a_target_outside_the_workspace_is_projected_and_said() -> None:
    run = run_of({"steps": [{"target": [0.5, 0.0, 0.3]}]})
    notices = run.start(lambda _n: None)
    assert any("outside the workspace" in n.text for n in notices)
    assert float(np.linalg.norm(run.target_m[:2])) <= 0.1 + 1e-9 and run.result.projected


def test_relative_to_waits_for_its_body_then_stops() -> None:
    run = run_of(
        {"steps": [{"relative_to": "object", "offset": [0.0, 0.0, 0.0]}]}, body_wait_periods=2
    )
    run.start(lambda _n: None)
    assert run.phase == WAITING and run.target_m is None
    assert not run.retry_start(lambda _n: None)
    assert run.retry_start(lambda _n: np.array([0.02, 0.01, 0.3]))
    assert np.allclose(run.target_m, [0.02, 0.01, 0.3])
    # Another run whose body never shows: stops after the allowed wait, release not needed.
    lost = run_of(
        {"steps": [{"target": [0, 0, 0.3]}, {"relative_to": "object"}]}, body_wait_periods=2
    )
    lost.start(lambda _n: None)
    walk(lost, 2)
    assert lost.index == 1 and lost.phase == WAITING
    notices = walk(lost, 3)
    assert lost.phase == STOPPED and "object not tracked" in lost.stop_request.reason
    assert any(n.severity == "error" for n in notices)


def test_stop_releases_a_grip_only_by_the_rule() -> None:
    for rule, release in [("release", True), ("keep", False)]:
        grip = {"name": "a", "target": [0, 0, 0.3], "action": "grip"}
        grip_then_wait = {"on_stop": rule, "steps": [grip, {"target": [0, 0, 0.3], "dwell": 5}]}
        run = run_of({"on_stop": rule, "steps": [{"target": [0, 0, 0.3], "action": "grip"}] * 1})
        run.start(lambda _n: None)
        walk(run, 2)
        run.action_done(True, "ok", lambda _n: None)
        assert run.phase == DONE  # a done task is not "stopped"
        again = run_of(grip_then_wait)
        again.start(lambda _n: None)
        assert not again.stop("before any grip").release_effector
        again = run_of(grip_then_wait)
        again.start(lambda _n: None)
        walk(again, 2)
        again.action_done(True, "ok", lambda _n: None)
        stop = again.stop("Ctrl-C")
        assert stop.release_effector is release and again.phase == STOPPED
        assert again.stop("later").reason == "Ctrl-C"  # the first reason stays


def test_a_refused_action_or_a_lost_tip_stops_the_task() -> None:
    run = run_of({"steps": [{"target": [0, 0, 0.3], "action": "grip"}]})
    run.start(lambda _n: None)
    walk(run, 2)
    run.action_done(False, "no air", lambda _n: None)
    assert run.phase == STOPPED and run.stop_request.reason == "effector refused grip: no air"
    blind = run_of({"steps": [{"target": [0, 0, 0.3], "dwell": 10}]}, tip_lost_periods=3)
    blind.start(lambda _n: None)
    nan = np.full(3, math.nan)
    for _ in range(2):
        blind.on_state(blind.target_m, nan, lambda _n: None)
    assert blind.phase == MOVING
    blind.on_state(blind.target_m, nan, lambda _n: None)
    assert "no measured tip for 3 periods" in blind.stop_request.reason


def test_follow_projects_limits_rate_ignores_small_moves_and_holds_when_lost() -> None:
    follow = FollowFilter(flat_workspace(), max_step_m=0.01, dead_band_m=0.002)
    follow.reset(np.array([0.0, 0.0, 0.3]))
    zero = np.zeros(3)
    small = follow.update(np.array([0.001, 0.001, 0.3]), zero)
    assert not small.moved and np.allclose(small.target_m, [0, 0, 0.3])
    far = follow.update(np.array([0.05, 0.0, 0.3]), zero)
    assert far.moved and far.limited and np.allclose(far.target_m, [0.01, 0.0, 0.3])
    outside = follow.update(np.array([0.5, 0.0, 0.3]), zero)
    assert outside.projected and np.allclose(outside.target_m, [0.02, 0.0, 0.3])
    lost = follow.update(None, zero)
    assert lost.lost and lost.newly_lost and np.allclose(lost.target_m, [0.02, 0.0, 0.3])
    assert not follow.update(None, zero).newly_lost
    back = follow.update(np.array([0.02, 0.005, 0.3]), np.array([0.0, -0.005, 0.0]))
    assert back.recovered and not back.moved  # the offset cancels the move: within the dead band
    with pytest.raises(ConfigError, match="dead_band_m"):
        FollowFilter(flat_workspace(), max_step_m=0.01, dead_band_m=0.01)


def test_a_follow_step_counts_no_period_while_its_body_is_lost() -> None:
    hand = {"pos": np.array([0.03, 0.0, 0.3])}
    run = run_of({"steps": [{"name": "h", "follow": "hand", "dwell": 4}]}, body_wait_periods=2)
    run.start(lambda _n: hand["pos"])
    walk(run, 3, resolve=lambda _n: hand["pos"])
    assert run.result.periods == 2
    notices = walk(run, 2, resolve=lambda _n: None)
    assert run.result.periods == 2  # no period counts while the hand is lost
    assert any("body hand lost: holding" in n.text for n in notices)
    walk(run, 1, resolve=lambda _n: None)
    assert run.phase == STOPPED and "body hand lost for 3 periods" in run.stop_request.reason
