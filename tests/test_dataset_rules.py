"""The dataset refuses frames that did not happen, each with its reason (synthetic bags)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import campaignbag
from bagmaker import S, campaign_bag
from softarm_ik.data.dataset import Dataset, DatasetError, from_bags, main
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


# ---- bags of the real arm's kind: many base poses, and a malformed message here and there ----


def rewritten(source: Path, target: Path, edit=None, extra=()) -> Path:
    """``source`` written again to ``target``: each message's bytes through ``edit(topic,
    index on its topic, bytes)``, and the ``extra`` messages (log time, topic, bytes) added."""
    from softarm_bag import BagMetadata, BagWriter, TopicInfo, bag_topics, read_messages
    from softarm_common.qos import qos_profile

    writer = BagWriter(target, custom_data=BagMetadata.read(source).custom_data)
    for topic, msgtype in bag_topics(source).items():
        writer.add_topic(TopicInfo(topic, msgtype, [qos_profile()]))
    seen: dict[str, int] = {}
    messages = []
    for message in read_messages(source, strict=True):
        index = seen[message.topic] = seen.get(message.topic, -1) + 1
        data = edit(message.topic, index, message.data) if edit else message.data
        messages.append((message.log_time_ns, message.topic, data))
    for log_ns, topic, data in sorted([*messages, *extra], key=lambda m: m[0]):
        writer.write(topic, data, log_ns, log_ns)
    writer.close()
    return target


#: A base orientation (the simulated arm's), and the base topic of the campaign bags.
BASE_Q = np.array([0.5, 0.5, 0.5, 0.5])
BASE_TOPIC = f"{campaignbag.NS}/bodies/arm_base"


def base_poses(count: int, seed: int) -> tuple[list, np.ndarray]:
    """``count`` base poses over the 8 frames of a campaign bag, as messages (log time,
    topic, bytes), and the quaternions of the usable ones. They scatter some degrees about
    ``BASE_Q``, are not all of unit length, half are written as -q (the same orientation),
    and one in fifty is unusable (a NaN position or a zero quaternion)."""
    from softarm_common.cdr import PoseWriter
    from softarm_common.geometry import quat_from_rotation_vector, quat_multiply

    rng = np.random.default_rng(seed)
    stamps = campaignbag.T0_NS + np.sort(rng.integers(0, 8 * campaignbag.PERIOD_NS, count))
    q = quat_multiply(BASE_Q, quat_from_rotation_vector(rng.normal(0, 0.05, (count, 3))))
    q *= rng.uniform(0.5, 2.0, (count, 1)) * rng.choice([-1.0, 1.0], (count, 1))
    position = np.tile([0.4, 0.0, 1.0], (count, 1))
    unusable = rng.uniform(size=count) < 0.02
    position[unusable & (rng.uniform(size=count) < 0.5), 0] = np.nan
    q[unusable & ~np.isnan(position[:, 0])] = 0.0
    writer = PoseWriter("world")
    messages = [
        (int(s), BASE_TOPIC, writer.of(position[i], q[i], int(s))) for i, s in enumerate(stamps)
    ]
    return messages, q[~unusable]


def expected_mean(q: np.ndarray) -> np.ndarray:
    """The mean orientation of quaternions (n, 4), worked out here: the top eigenvector of
    sum q q^T of the unit quaternions, w >= 0."""
    unit = q / np.linalg.norm(q, axis=1, keepdims=True)
    vector = np.linalg.eigh(unit.T @ unit)[1][:, -1]
    return vector if vector[3] >= 0 else -vector


def test_many_base_poses_give_the_mean_of_all_in_memory_that_does_not_grow(
    tmp_path, monkeypatch
) -> None:
    """The real arm records the base at 360 Hz (14 M poses in ten hours): the builder keeps
    what their mean orientation needs, not the poses, and the mean is that of them all."""
    import tracemalloc

    from softarm_ik.control.posture import BaseReference
    from softarm_ik.data import dataset

    monkeypatch.setattr(dataset, "_POSE_BATCH", 1000)  # the bound shows at test size
    per_frame = np.tile(BASE_Q, (8, 1))
    source = campaignbag.campaign_bag(tmp_path / "source", base_xyzw=per_frame)
    peaks, usable = {}, {}
    for count in (10_000, 50_000):
        extra, usable[count] = base_poses(count, seed=count)
        bag = rewritten(source, tmp_path / f"base{count}", extra=extra)
        tracemalloc.start()
        try:
            data = dataset.from_bags([bag])
            _, peaks[count] = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        samples = np.concatenate([per_frame, usable[count]])
        reference = data.base_reference
        assert reference.samples == len(samples) == 8 + len(usable[count])
        got = np.array(reference.quaternion_xyzw)
        assert np.allclose(got, expected_mean(samples), rtol=0, atol=2e-9)
        # ... and what the builder worked out from every pose before (to_meta rounds to 1e-9).
        old = BaseReference.from_samples(samples)
        assert np.allclose(got, old.quaternion_xyzw, rtol=0, atol=2e-9)
        assert data.provenance["episodes"][0]["base_orientation"]["samples"] == len(samples)
        assert f"mean of {len(samples)} samples" in data.summary()
        assert data.valid.all() and len(data) == 8
    # Every base pose held costs 64 bytes as a row, and more in the copies for the mean.
    growth = (peaks[50_000] - peaks[10_000]) / 40_000
    assert growth < 16, f"{growth:.0f} bytes more peak memory per base pose ({peaks})"


def truncated(topic: str, index: int, data: bytes) -> bytes:
    """One message of each campaign topic cut short, each in another field."""
    cut = {
        ("pressure_command", 6): 20,  # in the header's frame name: frame 6 has no command
        ("valve_state", 7): len(data) - 4,  # in its detail: frame 2's state at 2 s
        ("tip_pose", 4): 40,  # in the position: frame 4's only pose
        ("bodies/arm_base", 1): 30,  # frame 1's base pose
    }.get((topic.removeprefix(f"{campaignbag.NS}/"), index))
    return data if cut is None else data[:cut]


def test_a_message_too_short_for_its_type_is_dropped_counted_and_its_frame_judged_without_it(
    tmp_path, capsys
) -> None:
    from softarm_ik.data.dataset import MalformedMessageWarning

    source = campaignbag.campaign_bag(tmp_path / "source", base_xyzw=np.tile(BASE_Q, (8, 1)))
    bag = rewritten(source, tmp_path / "cut", truncated)
    whole = from_bags([source])
    with pytest.warns(MalformedMessageWarning, match=r"cut: dropped messages too short") as seen:
        data = from_bags([bag])
    assert len(seen) == 1
    # Frame 6 has no command: it is no row, and frame 7 after the hole is not a valid one
    # (a window over frames 5 and 7 would skip the command the arm went through).
    assert len(data) == 7 and len(whole) == 8 and whole.valid.all()
    rows = [0, 1, 2, 3, 4, 5, 7]
    assert np.array_equal(data.time_s, whole.time_s[rows])
    assert np.array_equal(data.commanded_kpa, whole.commanded_kpa[rows])
    assert np.array_equal(data.measured_kpa, whole.measured_kpa[rows])
    # Frame 2 lost a state (a 1.4 s gap in its settle window), frame 4 its only pose.
    assert data.reason.tolist() == [
        "",
        "",
        "valve_state_missing",
        "",
        "pose_missing",
        "",
        "command_dropped",
    ]
    assert np.isnan(data.tip_position_m[4]).all()
    kept = [0, 1, 2, 3, 5, 6]
    assert np.array_equal(data.tip_position_m[kept], whole.tip_position_m[rows][kept])
    episode = data.provenance["episodes"][0]
    assert episode["messages"] == {"command": 7, "state": 23, "pose": 7}
    assert data.base_reference.samples == 7
    t0, p = campaignbag.T0_NS, campaignbag.PERIOD_NS
    first = {
        "pressure_command": t0 + 6 * p,
        "valve_state": t0 + 2 * p + S * 2,
        "tip_pose": t0 + 4 * p + S * 5 // 2,
        "bodies/arm_base": t0 + p + S * 5 // 2,
    }
    malformed = episode["malformed_messages"]
    assert sorted(malformed) == sorted(f"{campaignbag.NS}/{t}" for t in first)
    for topic, log_ns in first.items():
        entry = malformed[f"{campaignbag.NS}/{topic}"]
        assert entry["messages"] == 1 and entry["first_log_time_ns"] == log_ns, topic
        assert "too short for its type" in entry["first_error"], topic
    line = next(x for x in data.summary().splitlines() if "too short" in x)
    assert line.startswith(f"{bag}: dropped messages too short for their type: ")
    for topic, log_ns in first.items():
        assert f"{campaignbag.NS}/{topic} 1 (the first at log time {log_ns / S:.3f} s)" in line
    assert "invalid, command_dropped: 1 frames, 22.0 s to 22.0 s" in data.summary()
    # The command line says it too, and the dataset file keeps the counts.
    out = tmp_path / "cut.npz"
    with pytest.warns(MalformedMessageWarning):
        assert main([str(bag), "-o", str(out), "--allow-invalid"]) == 0
    assert line in capsys.readouterr().out
    assert Dataset.load(out).provenance["episodes"][0]["malformed_messages"] == malformed


def test_a_topic_with_no_usable_message_is_an_error_naming_file_topic_and_log_time(
    tmp_path,
) -> None:
    source = campaignbag.campaign_bag(tmp_path / "source")

    def every(name: str):
        return lambda topic, _i, data: data[:20] if topic.endswith(f"/{name}") else data

    no_poses = rewritten(source, tmp_path / "no_poses", every("tip_pose"))
    with pytest.raises(
        DatasetError,
        match=r"no_poses: no usable geometry_msgs/msg/PoseStamped message on "
        r"/softarm/tip_pose: all 8 are too short for their type, the first at log time "
        r"3\.500 s \(a message too short for its type",
    ):
        from_bags([no_poses])
    no_commands = rewritten(source, tmp_path / "no_commands", every("pressure_command"))
    with pytest.raises(
        DatasetError,
        match=r"no_commands: no usable softarm_msgs/msg/PressureCommand message on "
        r"/softarm/pressure_command: all 8 .*, the first at log time 1\.000 s",
    ):
        from_bags([no_commands])
