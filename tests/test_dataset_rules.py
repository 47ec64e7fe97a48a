"""The dataset refuses frames that did not happen, each with its reason (synthetic bags)."""

from __future__ import annotations

import numpy as np

from bagmaker import S, campaign_bag
from softarm_ik.data.dataset import Dataset, from_bags, main
from softarm_ik.data.validity import FrameRules

P = 3 * S
T0 = 10 * S
CMD = np.array([100.0, 50.0, 0.0, 100.0, 50.0, 0.0])


def frame_messages(k: int, start: int, *, states=True, poses=True, **fault):
    """Valve states at 10 Hz and poses at 20 Hz over one frame, with one fault applied."""
    out_states, out_poses = [], []
    for i in range(1, 31):
        ns = start + i * P // 30
        applied, measured, enabled, status = CMD, CMD + 1.0, True, 0
        if fault.get("vented") and 1.5 * S <= ns - start <= 2.5 * S:
            applied, measured, enabled, status = np.zeros(6), CMD * 0.5, False, 1
        if fault.get("lagging"):
            measured = np.maximum(CMD - 30.0, 0.0)  # a gauge reads no vacuum
        if states:
            out_states.append((ns, applied, measured, enabled, status))
    for i in range(1, 61):
        ns = start + i * P // 60
        if fault.get("stale") and ns - start > 60_000_000:
            break  # lost after the first 60 ms
        if fault.get("collapsed"):
            ns = start + P - 100_000_000  # a stalled node stamped them all at once
        if poses:
            out_poses.append((ns, (0.001 * k, 0.0, 0.3)))
    return out_states, out_poses


def make_bag(path):
    """Ten frames: 0 and 9 fine, the others each with one way of not happening."""
    faults = {
        1: {"vented": True},
        2: {"lagging": True},
        3: {"stale": True},
        4: {"collapsed": True},
        7: {"poses": False},
    }
    commands, states, poses = [], [], []
    starts = [T0 + k * P for k in range(10)]
    starts[6] = starts[5]  # frames 5 and 6 went out with one stamp
    for k, start in enumerate(starts):
        commands.append((start, CMD))
        if k == 5:
            continue
        s, p = frame_messages(k, start, **faults.get(k, {}))
        states += s
        poses += p
    report = {"outcome": "complete", "failed": [{"frame": 8, "command_stamp_ns": starts[8]}]}
    campaign_bag(path, commands, states, poses, report=report)
    return starts


def test_each_way_of_not_happening_is_refused_with_its_reason(tmp_path) -> None:
    make_bag(tmp_path / "bag")
    data = from_bags([tmp_path / "bag"])
    assert len(data) == 10
    assert data.reason.tolist() == [
        "",
        "valves_not_enabled",  # vented by the watchdog from 1.5 s to 2.5 s
        "pressure_off_command",  # measured 30 kPa under the command all through
        "pose_stale",  # the last pose 60 ms after the command
        "stamps_collapsed",  # sixty poses with one stamp
        "stamps_collapsed",  # a frame of zero length (two commands, one stamp)
        "",
        "pose_missing",
        "redone",  # the collector judged it failed and sent it again
        "",
    ]
    assert data.valid.tolist() == [r == "" for r in data.reason]
    episode = data.provenance["episodes"][0]
    assert episode["invalid"]["stamps_collapsed"] == {"frames": 2, "first_s": 22.0, "last_s": 25.0}
    assert episode["redone_by_collector"] == 1 and episode["unexplained_invalid"] == 6
    # Loose thresholds let the lagging and stale frames through.
    loose = from_bags([tmp_path / "bag"], rules=FrameRules(tolerance_kpa=40.0, max_pose_age_s=3.0))
    assert loose.reason[2] == "" and loose.reason[3] == ""


def test_softarm_dataset_prints_reasons_and_refuses_too_many_invalid(tmp_path, capsys) -> None:
    make_bag(tmp_path / "bag")
    out = tmp_path / "data.npz"
    assert main([str(tmp_path / "bag"), "-o", str(out)]) == 2
    captured = capsys.readouterr()
    assert "invalid, valves_not_enabled: 1 frames, 13.0 s to 13.0 s" in captured.out
    assert "invalid, redone: 1 frames" in captured.out
    assert "6 of 9 frames (66.7 %) did not happen" in captured.err
    assert not out.exists()
    assert main([str(tmp_path / "bag"), "-o", str(out), "--allow-invalid"]) == 0
    saved = Dataset.load(out)
    assert saved.reason[1] == "valves_not_enabled" and int(saved.valid.sum()) == 3
    assert saved.select(slice(0, 2)).reason.tolist() == ["", "valves_not_enabled"]


def run_bags(tmp_path, run_a: str, run_b: str):
    """Two bags of a campaign whose recorder was replaced after frame 2's command.

    Frame 2 was recorded whole in bag ``a``, but the collector judged it not recorded
    after ``a`` ended and redid it in ``b``: only ``b``'s report names it.
    """
    starts = [T0 + k * P for k in range(5)]
    commands, states, poses = [], [], []
    for k in range(3):
        commands.append((starts[k], CMD))
        s, p = frame_messages(k, starts[k])
        states += s
        poses += p
    campaign_bag(tmp_path / "a", commands, states, poses, report={"failed": [], "run": run_a})
    commands, states, poses = [], [], []
    for k in (3, 4):
        commands.append((starts[k], CMD))
        s, p = frame_messages(k, starts[k])
        states += s
        poses += p
    failed = [{"frame": 2, "command_stamp_ns": starts[2], "reason": "not_recorded"}]
    campaign_bag(tmp_path / "b", commands, states, poses, report={"failed": failed, "run": run_b})
    return from_bags([tmp_path / "a", tmp_path / "b"])


def test_an_attempt_failed_in_a_later_bag_of_the_same_run_is_not_kept(tmp_path) -> None:
    data = run_bags(tmp_path, "r1", "r1")
    assert data.reason.tolist() == ["", "", "redone", "", ""]
    episode = data.provenance["episodes"][0]
    assert episode["redone_by_collector"] == 1 and episode["valid"] == 2
    assert episode["invalid"]["redone"]["frames"] == 1 and episode["unexplained_invalid"] == 0


def test_another_run_s_failures_leave_a_bag_alone(tmp_path) -> None:
    # Two campaigns on simulated clocks can share command stamps: only the run joins.
    data = run_bags(tmp_path, "r1", "r2")
    assert data.reason.tolist() == [""] * 5
