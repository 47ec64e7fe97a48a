"""Inputs a user can get wrong, fed to the real commands and nodes.

Each case asserts the one line ``<prog>: error: ...`` naming what and where, exit code
2, no traceback, and that no file was changed or created outside the output. Bags are
never destroyed by recovery: a damaged chunk costs only itself, a path outside the bag
is never followed, and a stray file is an error in every command.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped

from bagmaker import chunk_offsets
from campaignbag import campaign_bag
from harness import Probe, diag_values, executable, mocap_node_on
from softarm_bag import BagMetadata, BagWriter, McapScan, TopicInfo, read_messages
from softarm_common.qos import qos_profile
from softarm_common.ros import POSE_QOS
from softarm_ik.data.dataset import Dataset, from_simulation
from softarm_mocap.vrpn import VrpnServer
from softarm_sim import SimulatorConfig

PC = "softarm_msgs/msg/PressureCommand"

COMMANDS = {
    "bag_recover": ("softarm_bag", "bag_recover"),
    "softarm": ("softarm_tools", "softarm"),
    "softarm_dataset": ("softarm_ik", "softarm_dataset"),
    "softarm_train": ("softarm_ik", "softarm_train"),
    "bringup": ("softarm_bringup", "bringup"),
    "trc_to_bag": ("softarm_mocap", "trc_to_bag"),
}


def run(
    prog: str, *args: object, cwd: Path | None = None, timeout: float = 120
) -> subprocess.CompletedProcess:
    command = [str(executable(*COMMANDS[prog])), *map(str, args)]
    return subprocess.run(
        command, capture_output=True, text=True, timeout=timeout, check=False, cwd=cwd
    )


def one_line_error(result: subprocess.CompletedProcess, prog: str, *phrases: str) -> str:
    """The error line of a refused command, after checking it is exactly that."""
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    (line,) = lines
    assert line.startswith(f"{prog}: error: "), line
    for phrase in phrases:
        assert phrase in line, (phrase, line)
    return line


def tree(root: Path) -> dict[str, tuple[str, int]]:
    """Every file under ``root``: its content hash and modification time."""
    return {
        str(path.relative_to(root)): (
            hashlib.sha256(path.read_bytes()).hexdigest(),
            path.stat().st_mtime_ns,
        )
        for path in sorted(root.rglob("*"))
        if path.is_file()
    }


# ---------------------------------------------------------------------------------
# Bags: recovery never loses what was readable


def chunked_bag(path: Path, chunks: int = 10, per_chunk: int = 100) -> list[bytes]:
    """A complete bag of ``chunks`` chunks of ``per_chunk`` messages; returns the data."""
    writer = BagWriter(path, custom_data={"softarm_arm_config": '{"fingerprint": "f00d"}'})
    writer.add_topic(TopicInfo("/x", PC, [qos_profile()]))
    data = []
    for i in range(chunks * per_chunk):
        payload = i.to_bytes(4, "little") * 8
        writer.write("/x", payload, 1000 + i, 900 + i, i)
        data.append(payload)
        if i % per_chunk == per_chunk - 1:
            writer.flush()
    writer.close()
    return data


def flip_bit_in_chunk(file: Path, index: int) -> None:
    """Flip one bit in the message data of chunk ``index``: it fails its CRC."""
    data = bytearray(file.read_bytes())
    offset, length = chunk_offsets(file)[index]
    data[offset + 9 + length - 40] ^= 0x08
    file.write_bytes(bytes(data))


def test_recover_keeps_every_chunk_after_a_damaged_one_and_the_original(tmp_path) -> None:
    kept = chunked_bag(tmp_path / "bag")
    file = tmp_path / "bag" / "bag_0.mcap"
    assert len(chunk_offsets(file)) == 10
    flip_bit_in_chunk(file, 4)
    damaged = file.read_bytes()
    expected = kept[:400] + kept[500:]

    # The dataset's reading (strict) refuses the damaged chunk, naming it.
    with pytest.raises(Exception, match=r"bag_0\.mcap: 1 damaged chunk.*fails its CRC"):
        list(read_messages(tmp_path / "bag", strict=True))
    # bag info --check finds it; plain bag info does not read the data.
    check = run("softarm", "bag", "info", "--check", tmp_path / "bag")
    one_line_error(check, "softarm", "bag_0.mcap", "1 damaged chunk", "100 messages", "CRC")
    assert run("softarm", "bag", "info", tmp_path / "bag").returncode == 0

    result = run("bag_recover", tmp_path / "bag")
    assert result.returncode == 0, result.stderr
    assert "900 messages" in result.stdout and "lost: 100 messages" in result.stdout
    assert "fails its CRC" in result.stdout
    assert [m.data for m in read_messages(tmp_path / "bag", strict=True)] == expected
    assert (tmp_path / "bag" / "bag_0.mcap.orig").read_bytes() == damaged
    assert (tmp_path / "bag" / "metadata.yaml.orig").exists()
    meta = BagMetadata.read(tmp_path / "bag")
    assert meta.message_count == 900
    assert meta.custom_data == {"softarm_arm_config": '{"fingerprint": "f00d"}'}
    good = run("softarm", "bag", "info", "--check", tmp_path / "bag")
    assert good.returncode == 0 and "every chunk passes its CRC" in good.stdout
    # Nothing left to do: a second run changes nothing.
    before = tree(tmp_path)
    again = run("bag_recover", tmp_path / "bag")
    assert again.returncode == 0 and "nothing to recover" in again.stdout
    assert tree(tmp_path) == before


def test_recover_to_a_copy_leaves_the_bag_alone(tmp_path) -> None:
    kept = chunked_bag(tmp_path / "bag", chunks=4)
    flip_bit_in_chunk(tmp_path / "bag" / "bag_0.mcap", 1)
    before = tree(tmp_path / "bag")
    one_line_error(
        run("bag_recover", tmp_path / "bag", "-o", tmp_path / "bag"), "bag_recover", "inside it"
    )
    one_line_error(
        run("bag_recover", tmp_path / "bag", "-o", tmp_path / "bag" / "sub"),
        "bag_recover",
        "inside it",
    )
    result = run("bag_recover", tmp_path / "bag", "-o", tmp_path / "copy")
    assert result.returncode == 0, result.stderr
    assert tree(tmp_path / "bag") == before
    got = [m.data for m in read_messages(tmp_path / "copy", strict=True)]
    assert got == kept[:100] + kept[200:]


@pytest.mark.parametrize("where", ["relative", "absolute"])
def test_recover_never_follows_a_path_outside_the_bag(tmp_path, where: str) -> None:
    chunked_bag(tmp_path / "bag", chunks=2)
    victim = tmp_path / "x" / "x.mcap"
    victim.parent.mkdir()
    shutil.copy(tmp_path / "bag" / "bag_0.mcap", victim)
    victim.write_bytes(victim.read_bytes()[:-200])  # truncated: recovery would rewrite it
    meta_path = tmp_path / "bag" / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    listed = "../x/x.mcap" if where == "relative" else str(victim)
    meta["rosbag2_bagfile_information"]["files"][0]["path"] = listed
    meta["rosbag2_bagfile_information"]["relative_file_paths"] = [listed]
    meta_path.write_text(yaml.safe_dump(meta))
    before = tree(tmp_path)
    one_line_error(run("bag_recover", tmp_path / "bag"), "bag_recover", listed, "outside the bag")
    for command in (("bag", "info"), ("bag", "info", "--check")):
        one_line_error(run("softarm", *command, tmp_path / "bag"), "softarm", "outside the bag")
    assert tree(tmp_path) == before


def test_recover_refuses_rather_than_deletes(tmp_path) -> None:
    # A bag holding one empty file: nothing to recover, and the file stays.
    bag = tmp_path / "empty"
    bag.mkdir()
    (bag / "empty_0.mcap").write_bytes(b"")
    one_line_error(run("bag_recover", bag), "bag_recover", "empty_0.mcap", "nothing changed")
    assert (bag / "empty_0.mcap").exists()
    # A crash right after a split: the second file is empty. It is set aside, not deleted.
    kept = chunked_bag(tmp_path / "split", chunks=2)
    meta_path = tmp_path / "split" / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    info = meta["rosbag2_bagfile_information"]
    info["files"].append({**info["files"][0], "path": "split_1.mcap", "message_count": 0})
    meta_path.write_text(yaml.safe_dump(meta))
    (tmp_path / "split" / "split_1.mcap").write_bytes(b"")
    result = run("bag_recover", tmp_path / "split")
    assert result.returncode == 0, result.stderr
    assert "split_1.mcap: 0 bytes, no data: moved to split_1.mcap.orig" in result.stdout
    assert "every file was complete" not in result.stdout
    assert (tmp_path / "split" / "split_1.mcap.orig").exists()
    assert [m.data for m in read_messages(tmp_path / "split", strict=True)] == kept
    # Not MCAP at all: refused, nothing changed.
    bag = tmp_path / "text"
    bag.mkdir()
    (bag / "text_0.mcap").write_text("not an mcap file, and long enough to be no crash")
    before = tree(bag)
    one_line_error(run("bag_recover", bag), "bag_recover", "text_0.mcap", "not an MCAP file")
    assert tree(bag) == before


def test_recover_takes_the_arm_record_from_the_file_when_metadata_yaml_is_gone(tmp_path) -> None:
    arm = json.dumps(SimulatorConfig.default().record(0))
    writer = BagWriter(tmp_path / "bag", custom_data={"softarm_arm_config": arm})
    writer.add_topic(TopicInfo("/x", PC, [qos_profile(depth=7)]))
    for i in range(50):
        writer.write("/x", bytes(32), 1000 + i, 1000 + i)
    writer.flush()
    writer._file.stream.close()  # a crash: no footer, and metadata.yaml lost too
    (tmp_path / "bag" / "metadata.yaml").unlink()
    result = run("bag_recover", tmp_path / "bag")
    assert result.returncode == 0, result.stderr
    meta = BagMetadata.read(tmp_path / "bag")
    assert meta.custom_data["softarm_arm_config"] == arm
    assert meta.message_count == 50


# ---------------------------------------------------------------------------------
# Bags: a bag is exactly the files its metadata lists


def test_a_stray_mcap_is_the_same_error_in_every_command(tmp_path) -> None:
    bag = campaign_bag(tmp_path / "bag")
    shutil.copy(bag / "bag_0.mcap", bag / "stray.mcap")
    before = tree(tmp_path)
    out = tmp_path / "out"
    results = {
        "softarm": run("softarm", "bag", "info", bag),
        "bag_recover": run("bag_recover", bag),
        "softarm_dataset": run("softarm_dataset", bag, "-o", out / "d.npz"),
        "softarm_train": run("softarm_train", bag, "-o", out / "m.npz", "--epochs", "1"),
    }
    for prog, result in results.items():
        one_line_error(result, prog, "stray.mcap", "does not list")
    play = run("softarm", "bag", "play", bag, timeout=60)
    one_line_error(play, "softarm", "stray.mcap", "does not list")
    assert tree(tmp_path) == before and not out.exists()


@pytest.mark.parametrize(
    ("version", "phrase"),
    [(99, "metadata version 99"), ("nine", "version 'nine'"), (None, "version None")],
)
def test_bag_info_checks_the_metadata_version(tmp_path, version, phrase: str) -> None:
    bag = campaign_bag(tmp_path / "bag")
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    meta["rosbag2_bagfile_information"]["version"] = version
    meta_path.write_text(yaml.safe_dump(meta))
    one_line_error(run("softarm", "bag", "info", bag), "softarm", "metadata.yaml", phrase)
    one_line_error(run("softarm_dataset", bag, "-o", tmp_path / "d"), "softarm_dataset", phrase)


def test_bag_info_counts_from_the_files_and_says_where_metadata_differs(tmp_path) -> None:
    bag = campaign_bag(tmp_path / "bag", np.full((3, 6), 20.0))
    meta_path = bag / "metadata.yaml"
    meta = yaml.safe_load(meta_path.read_text())
    info = meta["rosbag2_bagfile_information"]
    for entry in info["topics_with_message_count"]:
        entry["message_count"] = 1000
    meta_path.write_text(yaml.safe_dump(meta))
    result = run("softarm", "bag", "info", bag)
    assert result.returncode == 0, result.stderr
    assert (
        "Topic: /softarm/pressure_command | Type: softarm_msgs/msg/PressureCommand | Count: 3 |"
        in result.stdout
    )
    assert "Rate: 0.333 Hz" in result.stdout  # 3 commands 3 s apart, not 1000 of them
    assert (
        "Warnings:" in result.stdout
        and "says topic /softarm/pressure_command has 1000" in result.stdout
    )
    # Without files: (older metadata), the counts still come from the files.
    del info["files"]
    meta_path.write_text(yaml.safe_dump(meta))
    result = run("softarm", "bag", "info", bag)
    assert result.returncode == 0, result.stderr
    assert "Messages:          15" in result.stdout  # 3 x (command, 3 states, pose)


# ---------------------------------------------------------------------------------
# softarm_dataset


def test_dataset_refuses_bad_bags_and_arguments(tmp_path) -> None:
    good = campaign_bag(tmp_path / "good")
    cases: list[tuple[list[object], tuple[str, ...]]] = [
        ([good, "-o", tmp_path / "d", "--period-s", "nan"], ("--period-s nan",)),
        ([good, "-o", tmp_path / "d", "--period-s", "0"], ("--period-s 0",)),
        ([good, "-o", tmp_path / "d", "--period-s", "-3"], ("--period-s -3",)),
        ([good, "-o", good / "d.npz"], ("inside the input",)),
    ]
    bad_json = campaign_bag(tmp_path / "json", custom_data={"softarm_arm_config": "{not json"})
    cases.append(([bad_json, "-o", tmp_path / "d"], ("json", "softarm_arm_config", "not JSON")))
    # Every frame without a pose inside it (poses 2.5 s after commands, frames 0.5 s long).
    cases.append(([good, "-o", tmp_path / "d", "--period-s", "0.5"], ("none valid",)))
    far = campaign_bag(tmp_path / "far", tips_m=np.tile([0.0, 0.0, 1e200], (8, 1)))
    cases.append(([far, "-o", tmp_path / "d"], ("far", "tip_position_m row 0", "reach")))
    high = campaign_bag(tmp_path / "high", np.full((8, 6), 1e6))
    cases.append(([high, "-o", tmp_path / "d"], ("high", "commanded_kpa row 0", "0 to 250")))
    # A bit flipped on disk: the dataset checks every CRC.
    damaged = campaign_bag(tmp_path / "damaged")
    data = bytearray((damaged / "damaged_0.mcap").read_bytes())
    offset, length = chunk_offsets(damaged / "damaged_0.mcap")[0]
    data[offset + 9 + length - 40] ^= 0x01
    (damaged / "damaged_0.mcap").write_bytes(bytes(data))
    cases.append(([damaged, "-o", tmp_path / "d"], ("damaged_0.mcap", "CRC", "bag_recover")))
    before = tree(tmp_path)
    for args, phrases in cases:
        one_line_error(run("softarm_dataset", *args), "softarm_dataset", *phrases)
    assert tree(tmp_path) == before
    result = run("softarm_dataset", good, "-o", tmp_path / "d")
    assert result.returncode == 0 and "valid 8" in result.stdout, result.stderr


# ---------------------------------------------------------------------------------
# softarm_train


@pytest.fixture(scope="module")
def datasets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("datasets")
    sim = from_simulation(n_frames=300, seed=2)
    files = {"good": sim.save(root / "good.npz")}

    def variant(name: str, change: Callable[[Dataset], None]) -> None:
        data = sim.select(np.arange(len(sim)))
        change(data)
        files[name] = data.save(root / f"{name}.npz")

    variant("kpa_1e6", lambda d: d.commanded_kpa.__setitem__((5, 1), 1e6))
    variant("kpa_minus", lambda d: d.commanded_kpa.__setitem__((7, 0), -50.0))
    variant(
        "tip_1e200",
        lambda d: (d.tip_position_m.__setitem__((9, 2), 1e200), d.valid.__setitem__(9, True)),
    )
    truncated = root / "truncated.npz"
    truncated.write_bytes(files["good"].read_bytes()[:5000])
    files["truncated"] = truncated
    with np.load(files["good"]) as archive:
        arrays = {k: archive[k] for k in archive.files}
    meta = json.loads(str(arrays.pop("metadata")))
    del meta["provenance"]
    no_provenance = root / "no_provenance.npz"
    np.savez(no_provenance, metadata=np.array(json.dumps(meta)), **arrays)
    files["no_provenance"] = no_provenance
    return files


@pytest.mark.parametrize(
    ("inputs", "extra", "phrases"),
    [
        (["good"], ["-o", "{good}"], ("output", "good.npz", "also an input")),
        (["truncated"], [], ("truncated.npz", "not a softarm dataset")),
        (["no_provenance"], [], ("no_provenance.npz", "no provenance")),
        (["good"], ["--learning-rate", "nan"], ("--learning-rate nan",)),
        (["good"], ["--batch-size", "0"], ("--batch-size 0",)),
        (["good"], ["--epochs", "0"], ("--epochs 0",)),
        (["good"], ["--threads", "0"], ("--threads 0",)),
        (["tip_1e200"], [], ("tip_1e200.npz", "tip_position_m row 9", "reach")),
        (["kpa_1e6"], [], ("kpa_1e6.npz", "commanded_kpa row 5", "0 to 250 kPa")),
        (["kpa_minus"], [], ("kpa_minus.npz", "commanded_kpa row 7", "0 to 250 kPa")),
    ],
)
def test_train_refuses_bad_inputs(datasets, tmp_path, inputs, extra, phrases) -> None:
    args = [datasets[name] for name in inputs]
    extra = [e.format(**{k: str(v) for k, v in datasets.items()}) for e in extra]
    if "-o" not in extra:
        extra = ["-o", str(tmp_path / "model.npz"), *extra]
    if "--epochs" not in extra:
        extra += ["--epochs", "1"]
    root = datasets["good"].parent
    before = tree(root)
    result = run("softarm_train", *args, *extra, "--quiet")
    one_line_error(result, "softarm_train", *phrases)
    assert tree(root) == before
    assert not list(tmp_path.iterdir())


# ---------------------------------------------------------------------------------
# Model files and ik_controller


@pytest.fixture(scope="module")
def bad_models(tmp_path_factory: pytest.TempPathFactory, datasets) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("models")
    good = root / "good.npz"
    result = run(
        "softarm_train",
        datasets["good"],
        "-o",
        good,
        "--epochs",
        "1",
        "--hidden",
        "4",
        "--layers",
        "1",
        "--fc",
        "4",
        "--min-train-windows",
        "16",
        "--quiet",
    )
    assert result.returncode == 0, result.stderr
    models = {}
    models["truncated"] = root / "truncated.npz"
    models["truncated"].write_bytes(good.read_bytes()[:3000])
    models["empty"] = root / "empty.npz"
    models["empty"].write_bytes(b"")
    with np.load(good) as archive:
        arrays = {k: archive[k] for k in archive.files}
    models["meta_not_json"] = root / "meta_not_json.npz"
    np.savez(models["meta_not_json"], **{**arrays, "meta": np.array("{format: oops")})
    wrong = dict(arrays)
    wrong["inverse/out.weight"] = np.zeros((5, 4))
    models["wrong_shape"] = root / "wrong_shape.npz"
    np.savez(models["wrong_shape"], **wrong)
    nan = dict(arrays)
    nan["forward/fc.bias"] = np.full(4, np.nan)
    models["nan"] = root / "nan.npz"
    np.savez(models["nan"], **nan)
    return models


@pytest.mark.parametrize(
    ("name", "phrase"),
    [
        ("truncated", "cannot read model file"),
        ("empty", "empty (0 bytes)"),
        ("meta_not_json", "meta document is not JSON"),
        ("wrong_shape", "inverse/out.weight has shape (5, 4)"),
        ("nan", "forward/fc.bias holds values that are not finite"),
    ],
)
def test_ik_controller_refuses_a_bad_model_before_it_is_ready(
    launch, bad_models, name, phrase
) -> None:
    node = launch.node(
        "softarm_ik",
        "ik_controller",
        params={"model": str(bad_models[name])},
        namespace="/softarm",
    )
    assert node.wait(timeout=30) == 2, node.log()
    log = node.log()
    assert phrase in log and str(bad_models[name]) in log, log
    assert "Traceback" not in log and "following" not in log, log


# ---------------------------------------------------------------------------------
# bringup


@pytest.mark.parametrize(
    ("config", "phrases"),
    [
        ("nodes: [1, 2]", ("nodes[0]", "a node entry is 1")),
        (
            "parameters: [1, 2]\nnodes: [{package: softarm_sim, executable: fake_hardware}]",
            ("parameters", "[1, 2]"),
        ),
        (
            "nodes: [{package: softarm_sim, executable: fake_hardware, remappings: [a, b]}]",
            ("node fake_hardware", "remappings"),
        ),
        (
            "nodes: [{package: softarm_sim, executable: fake_hardware, ready_timeout_s: soon}]",
            ("ready_timeout_s is 'soon'",),
        ),
        (
            "nodes: [{package: softarm_sim, executable: fake_hardware, required: maybe}]",
            ("required is 'maybe'",),
        ),
        ("nodes: []", ("'nodes' is empty",)),
    ],
)
def test_bringup_refuses_a_bad_config(tmp_path, config: str, phrases) -> None:
    (tmp_path / "set.yaml").write_text(config + "\n")
    result = run("bringup", tmp_path / "set.yaml", "--log-dir", tmp_path / "log", timeout=30)
    one_line_error(result, "bringup", "set.yaml", *phrases)
    assert not (tmp_path / "log").exists()


def test_bringup_refuses_a_directory_and_a_set_value_that_is_no_yaml(tmp_path) -> None:
    one_line_error(run("bringup", tmp_path, timeout=30), "bringup", "is a directory")
    (tmp_path / "set.yaml").write_text(
        "nodes: [{package: softarm_sim, executable: fake_hardware}]\n"
    )
    result = run(
        "bringup",
        tmp_path / "set.yaml",
        "--set",
        "fake_hardware.x={a: [",
        "--log-dir",
        tmp_path / "log",
        timeout=30,
    )
    one_line_error(result, "bringup", "--set fake_hardware.x={a: [", "not YAML")
    assert not (tmp_path / "log").exists()


# ---------------------------------------------------------------------------------
# softarm and trc_to_bag


@pytest.mark.parametrize(
    ("args", "phrase"),
    [
        (["bag", "play", "{bag}", "--delay", "inf"], "--delay inf"),
        (["bag", "play", "{bag}", "--delay", "-1"], "--delay -1"),
        (["topic", "hz", "/x", "std_msgs/msg/String", "-w", "0"], "-w/--window 0"),
        (
            ["topic", "echo", "bad name!", "std_msgs/msg/String"],
            "'bad name!' is not a valid ROS topic name",
        ),
        (["mocap", "check", "--seconds", "nan"], "--seconds"),
    ],
)
def test_softarm_refuses_unusable_arguments(tmp_path, args, phrase: str) -> None:
    bag = campaign_bag(tmp_path / "bag")
    args = [a.format(bag=bag) for a in args]
    one_line_error(run("softarm", *args, timeout=60), "softarm", phrase)


def test_trc_to_bag_refuses_to_write_over_its_input(tmp_path) -> None:
    trc = tmp_path / "take.trc"
    trc.write_text("PathFileType\t4\t(X/Y/Z)\ttake.trc\n")
    before = tree(tmp_path)
    one_line_error(run("trc_to_bag", trc, trc), "trc_to_bag", "over the input")
    one_line_error(run("trc_to_bag", trc, tmp_path), "trc_to_bag", "over the input")
    assert tree(tmp_path) == before


# ---------------------------------------------------------------------------------
# mocap_node: network input that cannot mislead


def test_a_far_pose_is_dropped_and_counted_never_published(launch, probe: Probe) -> None:
    with VrpnServer(port=0) as server:
        node = launch.node(
            "softarm_mocap",
            "mocap_node",
            params={"port": server.port, "base_body": "", "max_reach_m": 0.8},
            namespace="/softarm",
        )
        tips = probe.subscribe(PoseStamped, "/softarm/tip_pose", POSE_QOS)
        diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
        assert server.wait_for_clients(1, timeout=20), node.log()
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            server.publish("arm_tip", (5e4, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
            if "beyond max_reach_m" in node.log():
                break
            time.sleep(0.01)
        node.wait_for_log("beyond max_reach_m 0.8 m: dropped", timeout=5)
        counted = diagnostics.wait(
            lambda a: int(diag_values(a).get("tip_dropped.out_of_reach", 0)) > 0, timeout=10
        )
        assert diag_values(counted)["max_reach_m"] == "0.8"
        assert not tips.messages
        # A pose within reach still goes out.
        deadline = time.monotonic() + 20
        while not tips.messages and time.monotonic() < deadline:
            server.publish("arm_tip", (0.0, 0.0, 0.3), (0.0, 0.0, 0.0, 1.0))
            time.sleep(0.02)
        assert tips.messages and all(abs(m.pose.position.x) < 1 for m in tips.messages)
        assert node.stop(signal.SIGINT) == 0


def test_thousands_of_sender_names_write_short_log_lines(launch) -> None:
    with VrpnServer(port=0) as server:
        node = mocap_node_on(launch, server, stale_timeout_s=0.2)
        for i in range(3000):
            server.publish(f"body_{i:04d}", (0.0, 0.0, 0.3), (0.0, 0.0, 0.0, 1.0))
        node.wait_for_log("more bodies stale", timeout=20)
        time.sleep(1.0)
        assert node.stop(signal.SIGINT) == 0
    log = node.log()
    assert max(len(line) for line in log.splitlines()) < 500, max(log.splitlines(), key=len)
    assert len(log) < 20_000, len(log)
    assert "and " in log and " more" in log


def test_scan_reads_past_a_damaged_chunk(tmp_path) -> None:
    kept = chunked_bag(tmp_path / "bag", chunks=5)
    file = tmp_path / "bag" / "bag_0.mcap"
    flip_bit_in_chunk(file, 2)
    scan = McapScan(file)
    got = [m[4] for m in scan.messages()]
    assert got == kept[:200] + kept[300:]
    assert scan.complete and len(scan.damaged) == 1 and scan.damaged[0].messages == 100
    assert os.path.getsize(file) > 0
