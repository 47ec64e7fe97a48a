"""bag info without ROS: counts, rates, QoS and losses; clear errors for bad files."""

import sqlite3
from pathlib import Path

import pytest
from mcap.writer import Writer as McapWriter

from bagmaker import mcap_file, periodic, qos, write_bag
from softarm_bag import BagError
from softarm_bag.info import format_info, read_info
from softarm_bag.play.plan import PlanError, make_plan, without_clock
from softarm_tools.cli import main


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """/fast: 200 messages at 100 Hz; /slow: 20 at 10 Hz, latched; 3 lost on /fast."""
    return write_bag(
        tmp_path_factory.mktemp("info") / "known",
        {"/fast": periodic("/fast", 100, 200), "/slow": periodic("/slow", 10, 20)},
        offered={"/slow": [qos(transient=True, depth=1)]},
        lost={"/fast": 3, "/slow": 0},
    )


def test_counts_rates_times_and_losses_of_a_known_bag(bag: Path) -> None:
    info = read_info(bag)
    assert info.message_count == 220
    assert info.start_ns == 1_000_000_000
    assert info.duration_ns == 1_990_000_000  # the 200th /fast message, 1.99 s after the first
    fast, slow = info.topic("/fast"), info.topic("/slow")
    assert (fast.count, slow.count) == (200, 20)
    assert fast.rate_hz(info.duration_ns) == pytest.approx(100.0)
    assert slow.rate_hz(info.duration_ns) == pytest.approx(10.0)
    assert slow.offered_qos[0].durability == "transient_local"
    assert info.lost == {"/fast": 3, "/slow": 0}
    text = format_info(info)
    assert "Messages:          220" in text
    assert "Duration:          1.990000000s" in text
    assert (
        "Topic: /fast | Type: std_msgs/msg/String | Count: 200 | Rate: 100.000 Hz | "
        "Serialization Format: cdr | QoS: reliable, volatile, keep_last(10) | Lost: 3"
    ) in text
    assert "Count: 20 | Rate: 10.000 Hz" in text
    assert "reliable, transient_local, keep_last(1)" in text
    assert "Lost messages:     3 (/fast: 3)" in text
    assert "Storage id:        mcap (rosbag2 metadata version 9)" in text
    assert "Compression:       none" in text


def test_a_lone_mcap_file_reads_from_its_summary(bag: Path) -> None:
    info = read_info(mcap_file(bag))
    assert info.message_count == 220
    assert [(t.name, t.count) for t in info.topics] == [("/fast", 200), ("/slow", 20)]
    assert info.topic("/fast").rate_hz(info.duration_ns) == pytest.approx(100.0)
    assert info.lost == {"/fast": 3, "/slow": 0}  # from the embedded rosbag2 metadata record
    assert info.files[0].path == mcap_file(bag)


def test_a_bag_without_loss_counts_says_so(tmp_path: Path) -> None:
    plain = write_bag(tmp_path / "plain", {"/a": periodic("/a", 5, 1)})
    info = read_info(plain)
    assert info.lost is None
    assert info.topic("/a").rate_hz(info.duration_ns) is None
    assert "not recorded (not a softarm recorder bag)" in format_info(info)
    assert "Rate: n/a" in format_info(info)


def _copy(source: Path, target: Path, size: int | None = None) -> Path:
    data = source.read_bytes()
    target.write_bytes(data if size is None else data[:size])
    return target


def test_truncated_file_is_named_with_the_problem(bag: Path, tmp_path: Path) -> None:
    cut = _copy(mcap_file(bag), tmp_path / "cut.mcap", 3000)
    with pytest.raises(BagError, match="truncated") as error:
        read_info(cut)
    assert str(cut) in str(error.value)
    # Inside a bag directory too: the file named is the damaged one.
    directory = tmp_path / "bagdir"
    directory.mkdir()
    _copy(bag / "metadata.yaml", directory / "metadata.yaml")
    _copy(mcap_file(bag), directory / mcap_file(bag).name, 3000)
    with pytest.raises(BagError, match=f"{directory / mcap_file(bag).name}: truncated"):
        read_info(directory)


def test_foreign_files_are_refused_by_name(tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("hello")
    with pytest.raises(BagError, match=r"notes\.mcap: not an MCAP file"):
        read_info(text)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(BagError, match="empty"):
        read_info(empty)
    db3 = tmp_path / "old.db3"
    sqlite3.connect(db3).execute("create table t (x)").connection.commit()
    with pytest.raises(BagError, match="SQLite3"):
        read_info(db3)
    json_mcap = tmp_path / "json.mcap"
    with json_mcap.open("wb") as stream:
        writer = McapWriter(stream)
        writer.start(profile="", library="test")
        writer.finish()
    with pytest.raises(BagError, match="profile '', not a ROS 2 bag"):
        read_info(json_mcap)
    with pytest.raises(BagError, match="no such bag"):
        read_info(tmp_path / "missing")


def test_directory_without_metadata_points_at_its_files(bag: Path, tmp_path: Path) -> None:
    directory = tmp_path / "crashed"
    directory.mkdir()
    _copy(mcap_file(bag), directory / "crashed_0.mcap")
    with pytest.raises(BagError, match=r"no metadata\.yaml.*crashed_0\.mcap"):
        read_info(directory)
    (directory / "metadata.yaml").write_text(
        "rosbag2_bagfile_information: {storage_identifier: sqlite3}\n"
    )
    with pytest.raises(BagError, match="storage 'sqlite3'"):
        read_info(directory)


def test_plan_selects_remaps_and_refuses_unknown_topics(bag: Path) -> None:
    info = read_info(bag)
    plans = make_plan(info, ["slow"], ["/slow:=/replay/slow"])
    assert [(p.recorded, p.published, p.qos.durability) for p in plans] == [
        ("/slow", "/replay/slow", "transient_local")
    ]
    assert [p.recorded for p in make_plan(info)] == ["/fast", "/slow"]
    with pytest.raises(PlanError, match=r"no topic /nope.*it has /fast, /slow"):
        make_plan(info, ["/nope"])
    with pytest.raises(PlanError, match="OLD:=NEW"):
        make_plan(info, remaps=["/fast=/x"])
    with pytest.raises(PlanError, match="several topics to /x"):
        make_plan(info, remaps=["/fast:=/x", "/slow:=/x"])
    kept, dropped = without_clock(make_plan(info, remaps=["/slow:=/clock"]))
    assert [p.recorded for p in kept] == ["/fast"] and [p.recorded for p in dropped] == ["/slow"]


def test_command_line_prints_info_and_exits_2_on_errors(bag: Path, tmp_path: Path, capsys) -> None:
    assert main(["bag", "info", str(bag)]) == 0
    assert "Count: 200 | Rate: 100.000 Hz" in capsys.readouterr().out
    broken = _copy(mcap_file(bag), tmp_path / "b.mcap", 100)
    assert main(["bag", "info", str(broken)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("softarm: error: ") and "b.mcap: truncated" in err


def test_a_split_zstd_bag_of_our_writer_lists_every_file(tmp_path: Path) -> None:
    from softarm_bag import BagWriter, TopicInfo
    from softarm_common.qos import qos_profile

    writer = BagWriter(
        tmp_path / "split", split_duration_ns=1_000_000_000, compression="zstd", chunk_size=512
    )
    writer.add_topic(TopicInfo("/tick", "std_msgs/msg/String", [qos_profile(depth=7)]))
    for t, raw in periodic("/tick", 20, 60):  # 2.95 s: three files of 1 s
        writer.write("/tick", raw, t, t)
    writer.custom_data["softarm_lost_messages"] = '{"/tick": 1}'
    writer.close()
    info = read_info(tmp_path / "split")
    assert [f.path.name for f in info.files] == ["split_0.mcap", "split_1.mcap", "split_2.mcap"]
    assert sum(f.message_count for f in info.files) == 60 == info.message_count
    assert info.topic("/tick").rate_hz(info.duration_ns) == pytest.approx(20.0)
    assert info.compression == "zstd (chunk)"
    text = format_info(info)
    assert "Files:             split_0.mcap\n                   split_1.mcap\n" in text
    assert "keep_last(7)" in text and "Lost: 1" in text


def test_a_file_without_message_indexes_is_scanned_for_its_spans(tmp_path: Path) -> None:
    from mcap.writer import IndexType

    path = tmp_path / "plain.mcap"
    with path.open("wb") as stream:
        writer = McapWriter(stream, index_types=IndexType.NONE)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        channel = writer.register_channel("/tick", "cdr", schema, {"offered_qos_profiles": ""})
        for t, raw in periodic("/tick", 10, 11):
            writer.add_message(channel, log_time=t, data=raw, publish_time=t)
        writer.finish()
    info = read_info(path)
    assert info.topic("/tick").rate_hz(info.duration_ns) == pytest.approx(10.0)
    assert info.topic("/tick").count == 11
