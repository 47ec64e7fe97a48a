"""A bag a damaged disk corrupted: what can be read is read, and what is lost is said.

A record header (opcode and length) has no CRC, so a flipped bit there must cost the
one record, not the rest of the file; a chunk holding the channel records must not
make the messages after it crash recovery.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter

from bagmaker import chunk_offsets
from softarm_bag import (
    BagError,
    BagWriter,
    DamagedBagError,
    DamagedBagWarning,
    McapScan,
    TopicInfo,
    TruncatedBagWarning,
    read_messages,
    recover,
)
from softarm_bag.msgdefs import message_definition
from softarm_common.qos import qos_profile

PC = "softarm_msgs/msg/PressureCommand"
VALVES = "softarm_msgs/msg/ValveState"


def payload(i: int) -> bytes:
    return i.to_bytes(4, "little") * 8


def chunked_bag(path: Path, chunks: int = 10, per_chunk: int = 100) -> list[bytes]:
    """A complete bag of ``chunks`` chunks of ``per_chunk`` messages; returns the data."""
    writer = BagWriter(path)
    writer.add_topic(TopicInfo("/x", PC, [qos_profile()]))
    for i in range(chunks * per_chunk):
        writer.write("/x", payload(i), 1000 + i, 900 + i, i)
        if i % per_chunk == per_chunk - 1:
            writer.flush()
    writer.close()
    return [payload(i) for i in range(chunks * per_chunk)]


def corrupt(file: Path, offset: int, mask: int) -> None:
    """Flip the bits ``mask`` of the byte at ``offset``."""
    data = bytearray(file.read_bytes())
    data[offset] ^= mask
    file.write_bytes(bytes(data))


def corrupt_length(file: Path, index: int) -> int:
    """Flip a high bit of chunk ``index``'s length: it runs past the end. Its offset."""
    offset, _length = chunk_offsets(file)[index]
    corrupt(file, offset + 1 + 6, 0x01)  # the length's 7th byte: 2**48 bytes more
    return offset


def test_a_corrupted_chunk_length_costs_that_chunk_not_the_rest_of_the_file(tmp_path) -> None:
    kept = chunked_bag(tmp_path / "bag")
    file = tmp_path / "bag" / "bag_0.mcap"
    next_chunk, _length = chunk_offsets(file)[3]
    offset = corrupt_length(file, 2)
    expected = kept[:200] + kept[300:]

    scan = McapScan(file)
    assert [m[4] for m in scan.messages()] == expected
    assert scan.complete, scan.problem
    (damage,) = scan.damaged
    assert (damage.offset, damage.messages, damage.chunks) == (offset, 100, 1)
    assert (damage.start_ns, damage.end_ns) == (1200, 1299)
    assert damage.end == next_chunk  # where the scan went on
    assert "corrupted record header" in damage.describe()

    # Read like a damaged chunk: skipped with a warning, refused with strict.
    with pytest.warns(DamagedBagWarning, match=r"bag_0\.mcap: 1 damaged.*corrupted record"):
        assert [m.data for m in read_messages(tmp_path / "bag")] == expected
    with pytest.raises(DamagedBagError, match="bag_recover"):
        list(read_messages(tmp_path / "bag", strict=True))

    report = recover(tmp_path / "bag", output=tmp_path / "out")
    assert report.messages == 900 and report.lost_messages == 100
    text = str(report)
    assert "lost: 100 messages" in text and "corrupted record header" in text
    assert [m.data for m in read_messages(tmp_path / "out", strict=True)] == expected


def test_what_a_skipped_chunk_held_comes_from_the_summary_when_its_index_is_gone(
    tmp_path,
) -> None:
    kept = chunked_bag(tmp_path / "bag")
    file = tmp_path / "bag" / "bag_0.mcap"
    offset, length = chunk_offsets(file)[2]
    corrupt_length(file, 2)
    corrupt(file, offset + 9 + length, 0x80)  # its message index, right after it, too
    scan = McapScan(file)
    assert [m[4] for m in scan.messages()] == kept[:200] + kept[300:]
    (damage,) = scan.damaged
    assert damage.messages is None and "an unknown number of messages" in damage.describe()
    report = recover(tmp_path / "bag", output=tmp_path / "out")
    assert report.messages == 900
    assert report.lost_messages == 100 and report.lost_unknown == 0
    assert "lost: 100 messages" in str(report)


def test_a_corrupted_header_without_a_summary_says_the_rest_is_unreadable(tmp_path) -> None:
    kept = chunked_bag(tmp_path / "bag")
    file = tmp_path / "bag" / "bag_0.mcap"
    offset = corrupt_length(file, 2)
    file.write_bytes(file.read_bytes()[:-100])  # no footer: the summary cannot be found
    size = file.stat().st_size

    scan = McapScan(file)
    assert [m[4] for m in scan.messages()] == kept[:200]
    assert not scan.complete and scan.unread_from == offset
    assert f"truncated at byte {offset}" in scan.problem
    with pytest.warns(TruncatedBagWarning, match=r"bag_0\.mcap is truncated"):
        assert len(list(read_messages(tmp_path / "bag"))) == 200

    report = recover(tmp_path / "bag", output=tmp_path / "out")
    assert report.messages == 200
    assert report.unreadable == {"bag_0.mcap": (offset, size)}
    text = str(report)
    assert (
        f"unreadable in bag_0.mcap: the rest of the file, bytes {offset} to {size} "
        f"({size - offset} bytes), could not be read"
    ) in text
    assert "lost: whatever the unreadable rest of 1 file(s) held" in text


def test_a_chunk_whose_opcode_is_corrupted_is_found_missing_not_lost_silently(tmp_path) -> None:
    kept = chunked_bag(tmp_path / "bag")
    file = tmp_path / "bag" / "bag_0.mcap"
    offset, _length = chunk_offsets(file)[5]
    corrupt(file, offset, 0x01)  # chunk 0x06 -> message index 0x07: stepped over
    expected = kept[:500] + kept[600:]
    scan = McapScan(file)
    assert [m[4] for m in scan.messages()] == expected
    (damage,) = scan.damaged
    assert (damage.offset, damage.messages) == (offset, 100)
    assert (damage.start_ns, damage.end_ns) == (1500, 1599)
    assert "stepped over" in damage.describe()
    with pytest.warns(DamagedBagWarning, match=r"bag_0\.mcap: 1 damaged.*stepped over"):
        assert [m.data for m in read_messages(tmp_path / "bag")] == expected
    report = recover(tmp_path / "bag", output=tmp_path / "out")
    assert report.messages == 900 and report.lost_messages == 100
    assert [m.data for m in read_messages(tmp_path / "out", strict=True)] == expected


def test_recover_counts_what_the_summary_holds_and_the_scan_did_not_find(tmp_path) -> None:
    """A file without a chunk index: only its statistics can tell a chunk is missing."""
    bag = tmp_path / "bag"
    bag.mkdir()
    file = bag / "bag_0.mcap"
    with file.open("wb") as stream:
        writer = McapWriter(
            stream, chunk_size=2000, compression=CompressionType.NONE, index_types=IndexType.NONE
        )
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema(PC, "ros2msg", message_definition(PC).encode())
        channel = writer.register_channel("/x", "cdr", schema)
        for i in range(300):
            writer.add_message(channel, 1000 + i, payload(i), 1000 + i, i)
        writer.finish()
    offsets = chunk_offsets(file)
    assert len(offsets) > 3
    corrupt(file, offsets[2][0], 0x01)  # chunk 0x06 -> message index 0x07: stepped over
    scan = McapScan(file)
    read = len(list(scan.messages()))
    assert scan.complete and not scan.damaged and read < 300  # the scan cannot tell
    report = recover(bag, output=tmp_path / "out")
    assert report.messages == read and report.lost_messages == 300 - read
    assert f"lost: {300 - read} messages" in str(report)
    assert f"its summary counts 300, {read} readable" in report.rewritten["bag_0.mcap"]


def crashed_two_topic_bag(path: Path) -> tuple[list[bytes], list[bytes]]:
    """/x from the first chunk, /y from the second; no footer (a crash). The data of each."""
    writer = BagWriter(path)
    writer.add_topic(TopicInfo("/x", PC, [qos_profile()]))
    xs, ys = [], []
    for i in range(100):
        writer.write("/x", payload(i), 1000 + i, 1000 + i)
        xs.append(payload(i))
    writer.flush()  # chunk 0: the schema and channel of /x, 100 messages
    writer.add_topic(TopicInfo("/y", VALVES, [qos_profile()]))
    for i in range(100, 400):
        topic = "/x" if i % 3 == 0 else "/y"
        writer.write(topic, payload(i), 1000 + i, 1000 + i)
        (xs if topic == "/x" else ys).append(payload(i))
        if i % 100 == 99:
            writer.flush()
    assert writer._file is not None
    writer._file.stream.close()  # a crash: no summary, no footer
    return xs, ys


def test_recover_leaves_out_messages_whose_channel_record_was_in_a_damaged_chunk(
    tmp_path,
) -> None:
    xs, ys = crashed_two_topic_bag(tmp_path / "bag")
    file = tmp_path / "bag" / "bag_0.mcap"
    offset, length = chunk_offsets(file)[0]
    corrupt(file, offset + 9 + length - 40, 0x08)  # chunk 0 fails its CRC
    with pytest.raises(BagError, match=r"bag_0\.mcap: a message on channel 1.*bag_recover"):
        list(read_messages(tmp_path / "bag"))

    report = recover(tmp_path / "bag")
    unnamed = len(xs) - 100  # the /x messages after chunk 0
    assert report.messages == len(ys)
    assert report.unnamed == {"bag_0.mcap": unnamed}
    assert report.lost_messages == 100 + unnamed
    text = str(report)
    assert (
        f"left out of bag_0.mcap: {unnamed} messages on channels whose records were in a "
        "damaged chunk"
    ) in text
    assert f"lost: {100 + unnamed} messages" in text
    got = list(read_messages(tmp_path / "bag", strict=True))
    assert [m.data for m in got] == ys
    assert {(m.topic, m.msgtype) for m in got} == {("/y", VALVES)}


def test_a_complete_file_names_its_channels_from_the_summary_when_the_first_chunk_is_lost(
    tmp_path,
) -> None:
    kept = chunked_bag(tmp_path / "bag")
    file = tmp_path / "bag" / "bag_0.mcap"
    offset, length = chunk_offsets(file)[0]
    corrupt(file, offset + 9 + length - 40, 0x08)
    # Reading meets the messages before the summary's copy of their channel: it says
    # what to do.
    with pytest.raises(BagError, match=r"bag_0\.mcap: a message on channel 1.*bag_recover"):
        list(read_messages(tmp_path / "bag"))
    report = recover(tmp_path / "bag")
    assert report.messages == 900 and report.lost_messages == 100 and not report.unnamed
    got = list(read_messages(tmp_path / "bag", strict=True))
    assert [m.data for m in got] == kept[100:]
    assert {m.topic for m in got} == {"/x"}
