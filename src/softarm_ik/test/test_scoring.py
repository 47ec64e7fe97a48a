"""Scoring tracking runs from a bag with known errors, and the Figure-4 plot."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from softarm_bag import BagError, BagWriter, TopicInfo, typestore
from softarm_ik.control.trajectories import Workspace, planar_path
from softarm_ik.data.dataset import last_in_frames
from softarm_ik.evaluation.scoring import (
    POSE_TYPE,
    STATE_TYPE,
    plot_tracking,
    read_tracking,
    write_steps_csv,
)

SEC = 1_000_000_000


def write_run(
    bag: Path,
    errors_m: list[float],
    lead_in: int = 1,
    drop: int | None = None,
    gap: int | None = None,
    *,
    mode: str = "open",
    fell_back: tuple[int, ...] = (),
    store: Typestore | None = None,
) -> None:
    """A circle run: targets on a circle, tips off by ``errors_m`` along x at period end.

    Each step has a pose 1 s into its period (0.3 m off) and one at its end. Step
    ``drop`` loses its period-end pose; step ``gap`` loses both (no pose in its period).
    ``mode`` is the controller's; in a closed run the steps ``fell_back`` ran open loop.
    ``store``: a typestore with an older ControllerState (then ``mode`` is not written).
    """
    store = store or typestore(STATE_TYPE, POSE_TYPE)
    has_mode = any(name == "mode" for name, _ in store.fielddefs[STATE_TYPE][1])
    state_cls = store.types[STATE_TYPE]
    header_cls, time_cls = (
        store.types["std_msgs/msg/Header"],
        store.types["builtin_interfaces/msg/Time"],
    )
    point_cls, pose_cls = store.types["geometry_msgs/msg/Point"], store.types[POSE_TYPE]
    pose_body, quat = (
        store.types["geometry_msgs/msg/Pose"],
        store.types["geometry_msgs/msg/Quaternion"],
    )
    writer = BagWriter(bag)
    writer.add_topic(TopicInfo("/softarm/controller_state", STATE_TYPE))
    writer.add_topic(TopicInfo("/softarm/tip_pose", POSE_TYPE))
    labels = ["lead_in"] * lead_in + ["circle"] * len(errors_m)
    errors = [0.5] * lead_in + errors_m
    for k, (label, error) in enumerate(zip(labels, errors, strict=True)):
        t = (10 + 3 * k) * SEC
        target = np.array([0.05 * np.cos(k), 0.05 * np.sin(k), 0.28])
        header = header_cls(stamp=time_cls(sec=t // SEC, nanosec=0), frame_id="softarm_base")
        nan = point_cls(x=np.nan, y=np.nan, z=np.nan)
        fields = {
            "header": header,
            "step": k,
            "trajectory": label,
            "target": point_cls(*target),
            "predicted": nan,
            "measured": nan,
            "pressure_kpa": np.full(6, 10.0 * k),
            "closed_loop": mode == "closed" and k not in fell_back,
        }
        state = state_cls(**fields, **({"mode": mode} if has_mode else {}))
        writer.write("/softarm/controller_state", store.serialize_cdr(state, STATE_TYPE), t, t)
        for offset, wrong in ((1 * SEC, 0.3), (3 * SEC, error)):  # mid-period, then period end
            if k == gap or (k == drop and offset == 3 * SEC):
                continue
            stamp = t + offset
            tip = target + np.array([wrong, 0.0, 0.0])
            pose = pose_cls(
                header=header_cls(stamp=time_cls(sec=stamp // SEC, nanosec=0), frame_id="b"),
                pose=pose_body(position=point_cls(*tip), orientation=quat(0, 0, 0, 1)),
            )
            writer.write("/softarm/tip_pose", store.serialize_cdr(pose, POSE_TYPE), stamp, stamp)
    writer.close()


def test_errors_come_from_the_pose_at_the_end_of_each_period(tmp_path: Path) -> None:
    write_run(tmp_path / "run", [0.010, 0.020, 0.030, 0.040])
    (run,) = read_tracking(tmp_path / "run")
    assert run.trajectory == "circle" and not run.closed_loop
    assert np.allclose(run.errors_mm, [10, 20, 30, 40])
    summary = run.summary()
    assert summary["steps"] == 4 and summary["missing"] == 0
    assert np.isclose(summary["mean_mm"], 25) and np.isclose(summary["max_mm"], 40)
    assert np.isclose(summary["std_mm"], np.std([10, 20, 30, 40]))
    assert np.allclose(run.pressure_kpa[:, 0], [10, 20, 30, 40])  # lead-in removed


def test_a_period_without_a_pose_is_missing_not_scored(tmp_path: Path) -> None:
    write_run(tmp_path / "run", [0.010, 0.020, 0.030, 0.040], gap=2)
    (run,) = read_tracking(tmp_path / "run")
    # k=2, the second circle step, has no pose in its period (the previous step's
    # period-end pose is stamped exactly at its start, outside (t, t + P]).
    assert run.missing == 1
    assert np.isnan(run.measured_m[1]).all() and np.isfinite(np.delete(run.measured_m, 1, 0)).all()
    assert np.allclose(run.errors_mm, [10, 30, 40])  # the step is not scored ...
    summary = run.summary()
    assert summary["steps"] == 4 and summary["missing"] == 1  # ... but counted
    assert np.isclose(summary["mean_mm"], np.mean([10, 30, 40]))
    assert np.isclose(summary["max_mm"], 40)
    assert np.isclose(summary["std_mm"], np.std([10, 30, 40]))


def test_the_last_pose_in_the_period_is_scored(tmp_path: Path) -> None:
    write_run(tmp_path / "run", [0.010, 0.020, 0.030], drop=2)
    (run,) = read_tracking(tmp_path / "run")
    # Step k=2 has only its mid-period pose left ... which still lies in its period:
    # the last pose in (t, t+P] is used, so the step is scored, not missing.
    assert run.missing == 0 and np.allclose(run.errors_mm, [10, 300, 30])
    step_ns = np.array([0, 10, 20]) * SEC
    poses = np.array([[1.0], [2.0]])
    chosen = last_in_frames(np.array([5, 30]) * SEC, poses, step_ns, step_ns + 3 * SEC)
    assert np.isnan(chosen).all()
    chosen = last_in_frames(np.array([3, 13]) * SEC, poses, step_ns, step_ns + 3 * SEC)
    assert chosen[:2, 0].tolist() == [1.0, 2.0] and np.isnan(chosen[2, 0])


def test_a_bag_without_controller_state_is_a_clear_error(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "empty")
    writer.add_topic(TopicInfo("/softarm/tip_pose", POSE_TYPE))
    writer.close()
    with pytest.raises(BagError, match="no softarm_msgs/msg/ControllerState messages"):
        read_tracking(tmp_path / "empty")


def test_plot_writes_a_png(tmp_path: Path) -> None:
    write_run(tmp_path / "run", [0.01] * 8)
    (run,) = read_tracking(tmp_path / "run")
    rng = np.random.default_rng(0)
    cloud = np.column_stack([rng.uniform(-0.08, 0.08, (300, 2)), rng.normal(0.28, 1e-3, 300)])
    png = plot_tracking(
        run, planar_path("circle", 8), Workspace.from_positions(cloud), tmp_path / "fig/circle.png"
    )
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


#: ControllerState as it was before the ``mode`` field (bags recorded until 2026-12-18).
OLD_STATE = """std_msgs/Header header
uint32 step
string trajectory
geometry_msgs/Point target
geometry_msgs/Point predicted
geometry_msgs/Point measured
float64[6] pressure_kpa
bool closed_loop
"""


def test_a_closed_run_that_fell_back_is_one_run_and_says_how_often(tmp_path: Path) -> None:
    """Keyed by the controller's mode: stale-mocap steps stay in their closed-loop run."""
    write_run(tmp_path / "bag", [0.001] * 6, mode="closed", fell_back=(2, 4))
    (run,) = read_tracking(tmp_path / "bag")
    assert run.closed_loop and len(run.time_s) == 6
    summary = run.summary()
    assert summary["mode"] == "closed" and summary["open_loop_steps"] == 2
    open_run = tmp_path / "open"
    write_run(open_run, [0.001] * 3, mode="open")
    assert read_tracking(open_run)[0].summary()["open_loop_steps"] == 3


def test_a_bag_recorded_before_the_mode_field_still_scores(tmp_path: Path) -> None:
    """Older ControllerState messages (no ``mode``): each step's closed_loop is the mode."""
    old = get_typestore(Stores.ROS2_JAZZY)
    old.register(get_types_from_msg(OLD_STATE, STATE_TYPE))
    write_run(tmp_path / "bag", [0.002, 0.004], mode="closed", store=old)
    (run,) = read_tracking(tmp_path / "bag")
    assert run.closed_loop and run.open_loop_steps == 0
    np.testing.assert_allclose(run.errors_mm, [2.0, 4.0], atol=1e-6)


def test_the_worst_step_and_every_step_are_reported(tmp_path: Path) -> None:
    """summary names the worst scored step; steps.csv has one row a step, gaps left empty."""
    write_run(tmp_path / "bag", [0.002, 0.009, 0.001, 0.004], gap=3)  # bag step 3: run step 2
    (run,) = read_tracking(tmp_path / "bag")
    summary = run.summary()
    assert summary["worst_step"] == 1 and summary["first_mm"] == pytest.approx(2.0, abs=1e-6)
    rows = list(csv.DictReader(write_steps_csv([run], tmp_path / "steps.csv").open()))
    assert [r["step"] for r in rows] == ["0", "1", "2", "3"]
    assert [r["error_mm"] for r in rows] == ["2.00", "9.00", "", "4.00"]
    assert rows[2]["measured_x_mm"] == "" and rows[1]["mode"] == "open"
    assert float(rows[1]["measured_x_mm"]) - float(rows[1]["target_x_mm"]) == pytest.approx(9.0)
