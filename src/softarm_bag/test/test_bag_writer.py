"""Bags written by BagWriter, read back with rosbags and mcap: bytes, types, hashes, QoS."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader
from rosbags.typesys import get_types_from_msg

from softarm_bag import (
    BagError,
    BagWriteError,
    BagWriter,
    TopicInfo,
    read_messages,
    type_hash,
    typestore,
)
from softarm_common.qos import qos_profile

PC = "softarm_msgs/msg/PressureCommand"
VS = "softarm_msgs/msg/ValveState"
POSE = "geometry_msgs/msg/PoseStamped"


def pressure_bytes(i: int) -> bytes:
    store = typestore()
    cls = store.types[PC]
    header = store.types["std_msgs/msg/Header"](
        stamp=store.types["builtin_interfaces/msg/Time"](sec=i, nanosec=7), frame_id="softarm_base"
    )
    msg = cls(header=header, pressure_kpa=np.arange(6.0) * 10 + i)
    return bytes(store.serialize_cdr(msg, PC))


def write_bag(path, n: int = 300, **kwargs) -> list[tuple[str, int, int, bytes]]:
    writer = BagWriter(path, custom_data={"softarm_lost_messages": json.dumps({})}, **kwargs)
    writer.add_topic(TopicInfo("/softarm/pressure_command", PC, [qos_profile(depth=10)]))
    writer.add_topic(
        TopicInfo(
            "/softarm/tip_pose",
            POSE,
            [qos_profile(reliability="best_effort", depth=5, durability="transient_local")],
        )
    )
    sent = []
    for i in range(n):
        topic = "/softarm/pressure_command" if i % 3 else "/softarm/tip_pose"
        # Odd bytes on purpose: the writer must store them as they came.
        data = pressure_bytes(i) + (b"\x00\x01" if topic.endswith("tip_pose") else b"")
        writer.write(topic, data, 1_000_000_000 + i * 1000, 999_000_000 + i * 1000)
        sent.append((topic, 1_000_000_000 + i * 1000, 999_000_000 + i * 1000, data))
        if i % 50 == 0:
            writer.flush()
    writer.close()
    return sent


def test_rosbags_reads_every_message_with_exact_bytes_types_hashes_and_qos(tmp_path) -> None:
    sent = write_bag(tmp_path / "bag")
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == len(sent)
        by_topic = {c.topic: c for c in reader.connections}
        assert by_topic["/softarm/pressure_command"].msgtype == PC
        assert by_topic["/softarm/tip_pose"].msgtype == POSE
        assert by_topic["/softarm/pressure_command"].digest == type_hash(PC)
        assert type_hash(POSE) == typestore().hash_rihs01(POSE)
        qos = by_topic["/softarm/tip_pose"].ext.offered_qos_profiles[0]
        assert (qos.reliability.name, qos.durability.name, qos.depth) == (
            "BEST_EFFORT",
            "TRANSIENT_LOCAL",
            5,
        )
        got = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    assert got == [(t, log, data) for t, log, _pub, data in sent]
    # The stored definition parses into the same type rosbags knows.
    store = typestore()
    msg = store.deserialize_cdr(got[1][2], PC)
    assert list(msg.pressure_kpa) == [1.0, 11.0, 21.0, 31.0, 41.0, 51.0]


def test_mcap_reader_sees_ros2_profile_schemas_channels_and_summary(tmp_path) -> None:
    sent = write_bag(tmp_path / "bag")
    with (tmp_path / "bag" / "bag_0.mcap").open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(sent)
        chunks = summary.chunk_indexes
        assert chunks and all(c.message_index_offsets for c in chunks)
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {PC, POSE}
        assert all(s.encoding == "ros2msg" for s in schemas.values())
        text = schemas[POSE].data.decode()
        assert "\nMSG: std_msgs/Header\n" in text and "=" * 80 in text
        assert set(get_types_from_msg(text, POSE)) >= {POSE, "geometry_msgs/msg/Pose"}
        channels = {c.topic: c for c in summary.channels.values()}
        meta = channels["/softarm/tip_pose"].metadata
        assert meta["topic_type_hash"] == type_hash(POSE)
        assert yaml.safe_load(meta["offered_qos_profiles"])[0]["durability"] == "transient_local"
        got = [(c.topic, m.log_time, m.publish_time, m.data) for _, c, m in reader.iter_messages()]
        assert got == sent
        records = {m.name: m.metadata for m in reader.iter_metadata()}
        assert "rosbag2" in records
        info = yaml.safe_load(records["rosbag2"]["serialized_metadata"])
        assert info["rosbag2_bagfile_information"]["message_count"] == len(sent)


def test_metadata_yaml_has_every_version_9_key(tmp_path) -> None:
    write_bag(tmp_path / "bag")
    info = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())
    info = info["rosbag2_bagfile_information"]
    for key in [
        "version",
        "storage_identifier",
        "duration",
        "starting_time",
        "message_count",
        "topics_with_message_count",
        "compression_format",
        "compression_mode",
        "relative_file_paths",
        "files",
        "custom_data",
        "ros_distro",
    ]:
        assert key in info, key
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["bag_0.mcap"]
    topic = info["topics_with_message_count"][0]["topic_metadata"]
    assert isinstance(topic["offered_qos_profiles"], list)
    assert topic["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert info["custom_data"]["softarm_lost_messages"] == "{}"


def test_split_by_size_and_duration_keeps_every_message_and_metadata_current(tmp_path) -> None:
    sent = write_bag(tmp_path / "size", n=900, split_size_bytes=20_000, chunk_size=4096)
    info = yaml.safe_load((tmp_path / "size" / "metadata.yaml").read_text())
    files = info["rosbag2_bagfile_information"]["files"]
    assert len(files) >= 3
    assert sum(f["message_count"] for f in files) == len(sent)
    for f in files[:-1]:
        assert (tmp_path / "size" / f["path"]).stat().st_size < 20_000 + 8192
    with Reader(tmp_path / "size") as reader:
        assert [bytes(raw) for _c, _t, raw in reader.messages()] == [s[3] for s in sent]
    # Duration: 300 messages 1 us apart, split every 100 us.
    sent = write_bag(tmp_path / "dur", n=300, split_duration_ns=100_000)
    info = yaml.safe_load((tmp_path / "dur" / "metadata.yaml").read_text())
    assert len(info["rosbag2_bagfile_information"]["files"]) == 3
    assert [m.data for m in read_messages(tmp_path / "dur")] == [s[3] for s in sent]


def test_metadata_is_written_at_open_and_rewritten_at_each_split(tmp_path) -> None:
    writer = BagWriter(tmp_path / "b", split_size_bytes=5_000, chunk_size=1024)
    writer.add_topic(TopicInfo("/x", PC, [qos_profile()]))
    assert (tmp_path / "b" / "metadata.yaml").exists()
    data = pressure_bytes(1)
    for i in range(200):
        writer.write("/x", data, i, i)
    info = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())
    files = info["rosbag2_bagfile_information"]["files"]
    assert len(files) == len(writer.files) and len(files) > 1
    assert files[0]["message_count"] > 0  # the finished file's final count
    writer.close()


def test_unwritable_paths_and_bad_input_are_clear_errors(tmp_path) -> None:
    blocked = tmp_path / "a_file"
    blocked.write_text("not a directory")
    with pytest.raises(BagWriteError, match="a_file/bag"):
        BagWriter(blocked / "bag")
    write_bag(tmp_path / "exists", n=3)
    with pytest.raises(BagWriteError, match="already exists"):
        BagWriter(tmp_path / "exists")
    writer = BagWriter(tmp_path / "w")
    with pytest.raises(BagError, match="no_such_pkg"):
        writer.add_topic(TopicInfo("/y", "no_such_pkg/msg/Thing"))
    with pytest.raises(BagWriteError, match="add_topic"):
        writer.write("/never_added", b"x", 0, 0)
    writer.close()


def test_a_full_disk_is_a_clear_error_naming_the_file(tmp_path) -> None:
    full = "/dev/full"
    writer = BagWriter(tmp_path / "b")
    writer.add_topic(TopicInfo("/x", PC, [qos_profile()]))
    current = writer._current()
    current.stream.close()
    current.stream = open(full, "wb")  # noqa: SIM115 (the writer owns it)
    current.writer = type(current.writer)(current.stream)
    current.writer.start(profile="ros2")
    writer.write("/x", pressure_bytes(0), 1, 1)
    with pytest.raises(BagWriteError, match="disk is full") as error:
        writer.flush()
    assert "b_0.mcap" in str(error.value)


def test_an_older_message_definition_reads_what_was_recorded_before_a_field() -> None:
    """typestore_before cuts today's ControllerState before ``mode``; unknown fields fail."""
    from softarm_bag import SerdeError, UnknownTypeError, typestore, typestore_before

    state = "softarm_msgs/msg/ControllerState"
    old = typestore_before(state, "mode")
    names = [name for name, _ in old.fielddefs[state][1]]
    assert names[-1] == "closed_loop" and "mode" not in names
    header = old.types["std_msgs/msg/Header"](
        stamp=old.types["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="b"
    )
    point = old.types["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.3)
    message = old.types[state](header, 7, "circle", point, point, point, np.zeros(6), True)
    data = old.serialize_cdr(message, state)
    with pytest.raises(SerdeError):
        typestore(state).deserialize_cdr(data, state)
    assert old.deserialize_cdr(data, state).step == 7
    with pytest.raises(UnknownTypeError, match="no field 'colour'"):
        typestore_before(state, "colour")


def test_reading_a_bag_holds_a_chunk_not_the_file(tmp_path):
    """A ten-hour bag is gigabytes: the reader must not hold the whole file to read it."""
    import tracemalloc

    payload = bytes(range(256)) * 2
    writer = BagWriter(tmp_path / "long", chunk_size=1 << 18)
    writer.add_topic(TopicInfo("/softarm/tip_pose", POSE, [qos_profile()]))
    count = 20_000
    for i in range(count):
        writer.write("/softarm/tip_pose", payload, i * 1000, i * 1000)
    writer.close()
    size = sum(p.stat().st_size for p in (tmp_path / "long").glob("*.mcap"))
    assert size > 10_000_000
    tracemalloc.start()
    try:
        read = sum(1 for m in read_messages(tmp_path / "long", strict=True) if m.data == payload)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert read == count
    # One chunk (256 KB) and its copy, its message list, and slack: far below the file.
    assert peak < size / 5, f"reading a {size}-byte bag peaked at {peak} bytes"
