"""Datasets: validation, save and load, concat, summary."""

from __future__ import annotations

import json

import numpy as np
import pytest

from softarm_common.arm import ArmDescription
from softarm_ik.data.dataset import Dataset, DatasetError

ARM = ArmDescription.default().record()
OTHER_ARM = ArmDescription.default().replace(name="other", tool_length_m=0.02).record()


def make(n: int, episode: int = 0, arm: dict = ARM) -> Dataset:
    rng = np.random.default_rng(n)
    return Dataset(
        time_s=np.arange(n) * 3.0 + 1.0,
        commanded_kpa=rng.uniform(0, 250, (n, 6)),
        measured_kpa=rng.uniform(0, 250, (n, 6)),
        tip_position_m=rng.normal(0, 0.1, (n, 3)),
        tip_orientation_xyzw=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        valid=rng.uniform(size=n) > 0.1,
        episode=np.full(n, episode),
        provenance={"bags": ["x"]},
        arm_config=arm,
    )


def test_save_and_load_round_trip(tmp_path) -> None:
    data = make(50)
    path = data.save(tmp_path / "d")
    assert path.name == "d.npz"
    back = Dataset.load(path)
    for name in ("time_s", "commanded_kpa", "measured_kpa", "tip_position_m", "valid"):
        assert np.array_equal(getattr(back, name), getattr(data, name))
    assert back.provenance == data.provenance and back.arm_config == data.arm_config


def test_concat_keeps_episodes_apart_and_refuses_other_arms() -> None:
    joined = Dataset.concat([make(10, 0), make(5, 0), make(7, 4)])
    assert len(joined) == 22 and joined.n_episodes == 3
    assert list(np.unique(joined.episode)) == [0, 1, 2]
    assert [len(e) for e in joined.episodes()] == [10, 5, 7]
    with pytest.raises(DatasetError, match="different arms"):
        Dataset.concat([make(3), make(3, arm=OTHER_ARM)])


def test_bad_shapes_and_files_are_clear_errors(tmp_path) -> None:
    with pytest.raises(DatasetError, match="commanded_kpa"):
        Dataset(**{**make(4).__dict__, "commanded_kpa": np.zeros((4, 5))})
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(DatasetError, match=r"bad\.npz"):
        Dataset.load(bad)


def test_summary_reports_frames_valid_and_tip_range_in_mm() -> None:
    data = make(20)
    text = data.summary()
    assert f"frames 20, valid {int(data.valid.sum())}, episodes 1" in text
    lo = data.tip_position_m[data.valid][:, 0].min() * 1000
    assert f"x {lo:.1f}" in text


def test_from_simulation_makes_one_episode_with_the_arm_fingerprint() -> None:
    from softarm_ik.data.campaign import CollectionConfig
    from softarm_ik.data.dataset import from_simulation
    from softarm_sim import SimulatorConfig

    data = from_simulation(None, 40, seed=2)
    assert len(data) == 40 and data.n_episodes == 1
    assert data.fingerprint == SimulatorConfig.default().fingerprint(2)
    assert np.isnan(data.tip_position_m[~data.valid]).all()
    assert np.isfinite(data.tip_position_m[data.valid]).all()
    assert data.provenance["collection"]["seed"] == 2
    assert data.campaign_noise_kpa == CollectionConfig().noise_kpa


def test_campaign_noise_is_the_largest_its_campaigns_record() -> None:
    """Joined campaigns: the noisiest recorded one; one that records none adds nothing."""
    quiet, noisy, unrecorded = make(10), make(12, episode=1), make(14, episode=2)
    quiet.provenance = {"collection": {"noise_kpa": 3.0}}
    noisy.provenance = {"collection": {"noise_kpa": 10}}
    assert Dataset.concat([quiet, unrecorded, noisy]).campaign_noise_kpa == 10.0
    assert Dataset.concat([quiet, unrecorded]).campaign_noise_kpa == 3.0
    assert unrecorded.campaign_noise_kpa is None


# ---- from_bags: a synthetic bag with known values gives exactly those values ----

P_NS = 3_000_000_000
T0 = 1_000_000_000
NS = "/softarm"


def _store():
    from softarm_bag import typestore

    return typestore()


def _header(store, ns: int):
    return store.types["std_msgs/msg/Header"](
        stamp=store.types["builtin_interfaces/msg/Time"](
            sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000
        ),
        frame_id="softarm_base",
    )


def _valve_state(store, ns: int, commanded: np.ndarray, measured: np.ndarray):
    """An enabled, OK ``ValveState`` stamped ``ns``."""
    return store.types["softarm_msgs/msg/ValveState"](
        header=_header(store, ns),
        commanded_kpa=commanded,
        measured_kpa=measured,
        enabled=True,
        status=0,
        detail="ok",
    )


def synthetic_bag(path, frames: int = 6, arm: dict | None = None, pose_type: str | None = None):
    """Commands every 3 s; valve states and poses at 1 s steps; frame 2 has no pose."""
    from softarm_bag import BagWriter, TopicInfo
    from softarm_common.qos import qos_profile

    store = _store()
    t = store.types
    custom = {"softarm_arm_config": json.dumps(ARM if arm is None else arm)}
    writer = BagWriter(path, custom_data=custom)
    pose_type = pose_type or "geometry_msgs/msg/PoseStamped"
    for topic, msgtype in (
        ("pressure_command", "softarm_msgs/msg/PressureCommand"),
        ("valve_state", "softarm_msgs/msg/ValveState"),
        ("tip_pose", pose_type),
        ("other", "softarm_msgs/msg/PressureCommand"),
    ):
        writer.add_topic(TopicInfo(f"{NS}/{topic}", msgtype, [qos_profile()]))
    expected = {"cmd": [], "meas": [], "pos": [], "quat": [], "valid": []}

    def put(topic, msg, msgtype, ns):
        writer.write(f"{NS}/{topic}", bytes(store.serialize_cdr(msg, msgtype)), ns, ns)

    for k in range(frames):
        tk = T0 + k * P_NS
        cmd = np.array([k, 10 + k, 20 + k, 30 + k, 40 + k, 50.5 + k])
        put(
            "pressure_command",
            t["softarm_msgs/msg/PressureCommand"](header=_header(store, tk), pressure_kpa=cmd),
            "softarm_msgs/msg/PressureCommand",
            tk,
        )
        expected["cmd"].append(cmd)
        for j in (1, 2, 3):  # stamped tk+1s, tk+2s, tk+3s (the last exactly at frame end)
            s = tk + j * 1_000_000_000
            meas = cmd + j * 0.25
            put("valve_state", _valve_state(store, s, cmd, meas), "softarm_msgs/msg/ValveState", s)
            if k == 2:
                continue  # a mocap dropout for the whole frame
            pos = np.array([0.001 * k, -0.002 * j, 0.3 + 0.0001 * k])
            quat = np.array([0.0, 0.0, np.sin(0.1 * k), np.cos(0.1 * k)])
            if k == 4 and j == 3:
                pos = np.full(3, np.nan)  # the last sample of frame 4 is a NaN dropout
            pose = t["geometry_msgs/msg/PoseStamped"](
                header=_header(store, s),
                pose=t["geometry_msgs/msg/Pose"](
                    position=t["geometry_msgs/msg/Point"](x=pos[0], y=pos[1], z=pos[2]),
                    orientation=t["geometry_msgs/msg/Quaternion"](
                        x=quat[0], y=quat[1], z=quat[2], w=quat[3]
                    ),
                ),
            )
            if pose_type == "geometry_msgs/msg/PoseStamped":
                put("tip_pose", pose, pose_type, s)
            else:  # a wrong type on the topic
                wrong = t[pose_type](header=_header(store, s), pressure_kpa=cmd)
                put("tip_pose", wrong, pose_type, s)
        expected["meas"].append(cmd + 0.75)
        if k == 2:
            expected["pos"].append(np.full(3, np.nan))
            expected["quat"].append(np.full(4, np.nan))
        elif k == 4:  # the last valid one: stamped tk + 2 s
            expected["pos"].append(np.array([0.001 * k, -0.004, 0.3 + 0.0001 * k]))
            expected["quat"].append(quat)
        else:
            expected["pos"].append(np.array([0.001 * k, -0.006, 0.3 + 0.0001 * k]))
            expected["quat"].append(quat)
        expected["valid"].append(k != 2)
    writer.close()
    return {key: np.array(value) for key, value in expected.items()}


def test_from_bags_gives_exactly_the_known_values(tmp_path) -> None:
    from softarm_ik.data.dataset import ALIGNMENT_RULE, from_bags

    expected = synthetic_bag(tmp_path / "bag")
    data = from_bags([tmp_path / "bag"])
    assert len(data) == 6
    assert np.array_equal(data.time_s, (T0 + np.arange(6) * P_NS) / 1e9)
    assert np.array_equal(data.commanded_kpa, expected["cmd"])
    assert np.array_equal(data.measured_kpa, expected["meas"])
    assert np.array_equal(data.tip_position_m, expected["pos"], equal_nan=True)
    assert np.array_equal(data.tip_orientation_xyzw, expected["quat"], equal_nan=True)
    assert list(data.valid) == list(expected["valid"])
    assert data.arm_config == ARM
    assert data.provenance["alignment_rule"] == ALIGNMENT_RULE
    episode = data.provenance["episodes"][0]
    assert episode["messages"] == {"command": 6, "state": 18, "pose": 15}
    assert episode["period_s"] == 3.0


def test_two_bags_are_two_episodes_and_save_load_keeps_them(tmp_path) -> None:
    from softarm_ik.data.dataset import from_bags, main

    synthetic_bag(tmp_path / "a", frames=4)
    synthetic_bag(tmp_path / "b", frames=5)
    data = from_bags([tmp_path / "a", tmp_path / "b"])
    assert list(data.episode) == [0] * 4 + [1] * 5
    bags = [str(tmp_path / "a"), str(tmp_path / "b")]
    assert main([*bags, "-o", str(tmp_path / "d"), "--max-invalid", "0.25"]) == 0
    back = Dataset.load(tmp_path / "d.npz")
    assert np.array_equal(back.commanded_kpa, data.commanded_kpa)
    assert back.provenance["bags"] == [str((tmp_path / n).resolve()) for n in "ab"]


def test_bad_bags_are_errors_naming_the_file_and_the_problem(tmp_path, capsys) -> None:
    from softarm_ik.data.dataset import from_bags, main

    synthetic_bag(tmp_path / "ok")
    # Truncated: cut the file short.
    synthetic_bag(tmp_path / "cut")
    mcap = tmp_path / "cut" / "cut_0.mcap"
    mcap.write_bytes(mcap.read_bytes()[:-300])
    with pytest.raises(DatasetError, match=r"cut_0\.mcap is truncated.*bag_recover"):
        from_bags([tmp_path / "cut"])
    # Wrong type on tip_pose.
    synthetic_bag(tmp_path / "wrong", pose_type="softarm_msgs/msg/PressureCommand")
    with pytest.raises(
        DatasetError, match=r"tip_pose is softarm_msgs/msg/PressureCommand, expected geometry_msgs"
    ):
        from_bags([tmp_path / "wrong"])
    # Wrong namespace: the topics are not there; the message lists what is.
    with pytest.raises(DatasetError, match=r"no softarm_msgs.*/softarm/pressure_command \("):
        from_bags([tmp_path / "ok"], namespace="/elsewhere")
    # Not a bag.
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetError, match="empty"):
        from_bags([tmp_path / "empty"])
    # Two arms.
    synthetic_bag(tmp_path / "other", arm=OTHER_ARM)
    with pytest.raises(
        DatasetError, match=r"different arms: .*ok is 'softarm-default' .*differ in name"
    ):
        from_bags([tmp_path / "ok", tmp_path / "other"])
    # The arm to check against is only checked.
    assert from_bags([tmp_path / "other"], arm=OTHER_ARM).arm_config == OTHER_ARM
    with pytest.raises(DatasetError, match=r"the bags record arm 'other'.*differ in name"):
        from_bags([tmp_path / "other"], arm=ARM)
    # A bag that records no arm, or a forged one.
    synthetic_bag(tmp_path / "armless", arm={})
    with pytest.raises(DatasetError, match="armless: records no arm"):
        from_bags([tmp_path / "armless"])
    synthetic_bag(tmp_path / "forged", arm={**ARM, "fingerprint": "beefbeefbeef"})
    with pytest.raises(DatasetError, match="forged: fingerprint beefbeefbeef does not match"):
        from_bags([tmp_path / "forged"])
    assert main([str(tmp_path / "cut"), "-o", str(tmp_path / "x")]) == 2
    assert "cut_0.mcap" in capsys.readouterr().err


def test_softarm_dataset_prints_a_summary(tmp_path, capsys) -> None:
    from softarm_ik.data.dataset import main

    synthetic_bag(tmp_path / "bag")
    # One frame of six has no pose: more than the default 5 % invalid.
    assert main([str(tmp_path / "bag"), "-o", str(tmp_path / "out.npz")]) == 2
    captured = capsys.readouterr()
    assert "invalid, pose_missing: 1 frames, 7.0 s to 7.0 s" in captured.out
    assert "1 of 6 frames (16.7 %) did not happen" in captured.err
    assert not (tmp_path / "out.npz").exists()
    assert main([str(tmp_path / "bag"), "-o", str(tmp_path / "out.npz"), "--allow-invalid"]) == 0
    out = capsys.readouterr().out
    assert "frames 6, valid 5, episodes 1" in out
    assert "tip mm: x 0.0 to 5.0" in out
    assert "commanded kPa: 0.0 to 55.5" in out


def test_from_bags_streams_poses_in_batches_to_the_alignment_rule(tmp_path, monkeypatch) -> None:
    """Poses out of stamp order, sharing stamps across batches: each frame's end pose is
    the last valid one stamped in (t_k, e_k], of equal stamps the one recorded last."""
    from softarm_bag import BagWriter, TopicInfo
    from softarm_common.qos import qos_profile
    from softarm_ik.data import dataset

    monkeypatch.setattr(dataset, "_POSE_BATCH", 7)  # a frame's poses span batches
    store = _store()
    t = store.types
    writer = BagWriter(tmp_path / "bag", custom_data={"softarm_arm_config": json.dumps(ARM)})
    for topic, msgtype in (
        ("pressure_command", "softarm_msgs/msg/PressureCommand"),
        ("valve_state", "softarm_msgs/msg/ValveState"),
        ("tip_pose", "geometry_msgs/msg/PoseStamped"),
    ):
        writer.add_topic(TopicInfo(f"{NS}/{topic}", msgtype, [qos_profile()]))

    def put(topic, msg, msgtype, ns):
        writer.write(f"{NS}/{topic}", bytes(store.serialize_cdr(msg, msgtype)), ns, ns)

    rng = np.random.default_rng(3)
    frames, poses = 30, []  # poses as recorded: (stamp, position, usable)
    for k in range(frames):
        tk = T0 + k * P_NS
        cmd = np.full(6, 10.0 + k)
        put(
            "pressure_command",
            t["softarm_msgs/msg/PressureCommand"](header=_header(store, tk), pressure_kpa=cmd),
            "softarm_msgs/msg/PressureCommand",
            tk,
        )
        for j in range(1, 31):
            s = tk + j * 100_000_000
            put("valve_state", _valve_state(store, s, cmd, cmd), "softarm_msgs/msg/ValveState", s)
        # Stamps drawn around the frame's end, some before its start, some repeated.
        stamps = tk + rng.integers(-3, 31, size=12) * 100_000_000
        if k % 5 == 1:
            stamps[-1] = stamps[:-1].max()  # the end pose's stamp twice: collapsed
        for s in stamps:
            pos = rng.normal(0, 0.1, 3)
            usable = rng.uniform() > 0.15
            if not usable:
                pos[0] = np.nan
            poses.append((int(s), pos, usable))
            pose = t["geometry_msgs/msg/PoseStamped"](
                header=_header(store, int(s)),
                pose=t["geometry_msgs/msg/Pose"](
                    position=t["geometry_msgs/msg/Point"](x=pos[0], y=pos[1], z=pos[2]),
                    orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                ),
            )
            put("tip_pose", pose, "geometry_msgs/msg/PoseStamped", T0 + len(poses))
    writer.close()
    data = dataset.from_bags([tmp_path / "bag"], period_s=3.0)

    collapsed = 0
    for k in range(frames):
        start, end = T0 + k * P_NS, T0 + (k + 1) * P_NS
        before = [(s, i) for i, (s, _p, ok) in enumerate(poses) if ok and s <= end]
        if not before or max(before)[0] <= start:
            assert np.isnan(data.tip_position_m[k]).all() and data.reason[k] == "pose_missing"
            continue
        stamp, last = max(before)
        assert np.array_equal(data.tip_position_m[k], poses[last][1]), k
        shared = sum(s == stamp for s, _i in before)
        collapsed += shared > 1
        expected = "stamps_collapsed" if shared > 1 else "pose_stale" if end - stamp > 1e9 else ""
        assert data.reason[k] == expected, k
    assert collapsed >= 4
    assert data.provenance["episodes"][0]["messages"]["pose"] == len(poses)
