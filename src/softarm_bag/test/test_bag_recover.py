"""A bag cut short (kill -9, power loss) reads up to its last whole chunk and recovers."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import warnings

import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from softarm_bag import (
    LOST_MESSAGES_KEY,
    BagError,
    BagMetadata,
    BagWriter,
    McapScan,
    TopicInfo,
    TruncatedBagError,
    TruncatedBagWarning,
    read_messages,
    recover,
)
from softarm_bag.recover import main as recover_main
from softarm_common.qos import qos_profile

PC = "softarm_msgs/msg/PressureCommand"


def crashed_bag(path, flushed: int, extra: int) -> list[bytes]:
    """Write ``flushed`` messages and flush, then ``extra`` more, and die without closing."""
    script = textwrap.dedent(
        f"""
        import os
        from softarm_bag import BagWriter, TopicInfo
        from softarm_common.qos import qos_profile
        writer = BagWriter({str(path)!r}, custom_data={{"softarm_arm_config": "{{}}"}})
        writer.add_topic(TopicInfo("/x", {PC!r}, [qos_profile(depth=7)]))
        for i in range({flushed + extra}):
            writer.write("/x", i.to_bytes(4, "little") * 8, 1000 + i, 900 + i, i)
            if i == {flushed} - 1:
                writer.flush()
        os._exit(0)  # no close: what a kill -9 leaves
        """
    )
    subprocess.run([sys.executable, "-c", script], check=True)
    return [i.to_bytes(4, "little") * 8 for i in range(flushed)]


def test_a_killed_writer_leaves_every_flushed_chunk_readable(tmp_path) -> None:
    kept = crashed_bag(tmp_path / "bag", flushed=120, extra=30)
    mcap = tmp_path / "bag" / "bag_0.mcap"
    scan = McapScan(mcap)
    assert [m[4] for m in scan.messages()] == kept
    assert not scan.complete and "no footer" in scan.problem
    with pytest.warns(TruncatedBagWarning, match=r"bag_0\.mcap"):
        assert [m.data for m in read_messages(tmp_path / "bag")] == kept
    with pytest.raises(TruncatedBagError, match="bag_recover"):
        list(read_messages(tmp_path / "bag", strict=True))


def test_recover_makes_a_complete_bag_that_rosbags_and_mcap_read(tmp_path) -> None:
    kept = crashed_bag(tmp_path / "bag", flushed=120, extra=30)
    report = recover(tmp_path / "bag")
    assert report.messages == 120 and "bag_0.mcap" in report.rewritten
    with Reader(tmp_path / "bag") as reader:
        assert reader.message_count == 120
        (connection,) = reader.connections
        assert connection.msgtype == PC and connection.digest.startswith("RIHS01_")
        assert connection.ext.offered_qos_profiles[0].depth == 7
        assert [bytes(raw) for _c, _t, raw in reader.messages()] == kept
    assert BagMetadata.read(tmp_path / "bag").custom_data == {"softarm_arm_config": "{}"}
    with (tmp_path / "bag" / "bag_0.mcap").open("rb") as stream:
        reader = make_reader(stream)
        messages = list(reader.iter_messages())
        assert [m.data for _s, _c, m in messages] == kept
        assert [m.log_time for _s, _c, m in messages] == list(range(1000, 1120))
        assert [m.publish_time for _s, _c, m in messages][:2] == [900, 901]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(list(read_messages(tmp_path / "bag"))) == 120
    # A second run finds nothing to do.
    assert recover(tmp_path / "bag").rewritten == {}


def test_recovered_loss_counts_are_the_last_flushed_not_those_of_the_last_split(
    tmp_path,
) -> None:
    """metadata.yaml is written as a file opens; the losses counted after it must survive."""
    bag = tmp_path / "bag"
    script = textwrap.dedent(
        f"""
        import os
        from softarm_bag import LOST_MESSAGES_KEY, BagWriter, TopicInfo
        from softarm_common.qos import qos_profile
        writer = BagWriter({str(bag)!r}, split_duration_ns=50,
                           custom_data={{"softarm_arm_config": "{{}}",
                                         LOST_MESSAGES_KEY: '{{"/x": 0}}'}})
        writer.add_topic(TopicInfo("/x", {PC!r}, [qos_profile()]))
        for i in range(100):
            writer.write("/x", bytes([i]) * 8, 1000 + i, 1000 + i, i)
            if i == 70:
                writer.custom_data[LOST_MESSAGES_KEY] = '{{"/x": 3}}'
                writer.flush()
            if i == 90:
                writer.custom_data[LOST_MESSAGES_KEY] = '{{"/x": 5}}'  # never flushed
        os._exit(0)
        """
    )
    subprocess.run([sys.executable, "-c", script], check=True)
    assert BagMetadata.read(bag).custom_data[LOST_MESSAGES_KEY] == '{"/x": 0}'  # the split's
    without_yaml = tmp_path / "without_yaml"
    recover(bag, output=tmp_path / "copy")
    recovered = BagMetadata.read(tmp_path / "copy")
    assert [f.path for f in recovered.files] == ["bag_0.mcap", "bag_1.mcap"]
    assert recovered.custom_data == {"softarm_arm_config": "{}", LOST_MESSAGES_KEY: '{"/x": 3}'}
    shutil.copytree(bag, without_yaml)
    (without_yaml / "metadata.yaml").unlink()
    for name in ("bag_0.mcap", "bag_1.mcap"):
        (without_yaml / name).rename(without_yaml / name.replace("bag_", "without_yaml_"))
    recover(without_yaml)
    assert BagMetadata.read(without_yaml).custom_data[LOST_MESSAGES_KEY] == '{"/x": 3}'


def test_recover_cuts_at_any_byte_and_rebuilds_a_missing_metadata_yaml(tmp_path) -> None:
    writer = BagWriter(tmp_path / "bag", chunk_size=10**9)
    writer.add_topic(TopicInfo("/x", PC, [qos_profile()]))
    for i in range(100):
        writer.write("/x", bytes([i]) * 20, i, i)
        if i % 10 == 9:
            writer.flush()
    writer.close()
    whole = (tmp_path / "bag" / "bag_0.mcap").read_bytes()
    for cut in range(9, len(whole), 97):
        bag = tmp_path / f"cut{cut}"
        bag.mkdir()
        (bag / f"cut{cut}_0.mcap").write_bytes(whole[:cut])
        report = recover(bag)
        got = [m.data for m in read_messages(bag)]
        assert got == [bytes([i]) * 20 for i in range(len(got))]  # a prefix, in order
        assert len(got) % 10 == 0 and report.messages == len(got)
        assert (bag / "metadata.yaml").exists()


def test_recover_refuses_what_is_no_mcap_file_naming_it(tmp_path, capsys) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "bag_0.mcap").write_bytes(b"this is not an mcap file at all, it is text")
    with pytest.raises(BagError, match=r"bag_0\.mcap"):
        recover(bag)
    assert recover_main([str(bag)]) == 2
    assert "bag_0.mcap" in capsys.readouterr().err
    os.remove(bag / "bag_0.mcap")


def test_a_bag_is_exactly_the_files_its_metadata_lists(tmp_path) -> None:
    from softarm_bag import bag_files

    writer = BagWriter(tmp_path / "bag")
    writer.add_topic(TopicInfo("/x", PC, [qos_profile()]))
    writer.write("/x", bytes(32), 1, 1)
    writer.close()
    bag = tmp_path / "bag"
    assert bag_files(bag) == [bag / "bag_0.mcap"]
    assert bag_files(bag / "metadata.yaml") == [bag / "bag_0.mcap"]
    # A symbolic link leading outside the bag is not followed.
    (tmp_path / "outside.mcap").write_bytes((bag / "bag_0.mcap").read_bytes())
    (bag / "bag_0.mcap").rename(bag / "kept.bin")
    (bag / "bag_0.mcap").symlink_to(tmp_path / "outside.mcap")
    with pytest.raises(BagError, match="outside the bag"):
        bag_files(bag)
    with pytest.raises(BagError, match="outside the bag"):
        recover(bag)
    (bag / "bag_0.mcap").unlink()
    with pytest.raises(BagError, match=r"lists bag_0\.mcap, which is missing"):
        bag_files(bag)
    (bag / "kept.bin").rename(bag / "bag_0.mcap")
    (bag / "metadata.yaml").unlink()
    with pytest.raises(BagError, match=r"no metadata\.yaml.*bag_recover"):
        bag_files(bag)


def test_recovering_a_long_bag_holds_a_chunk_not_its_messages(tmp_path) -> None:
    """A crashed ten-hour campaign is gigabytes: recovery must stream it, not hold it."""
    import tracemalloc

    payload = bytes(range(256)) * 2
    writer = BagWriter(tmp_path / "long", chunk_size=1 << 18)
    writer.add_topic(TopicInfo("/x", PC, [qos_profile()]))
    for i in range(20_000):
        writer.write("/x", payload, 1000 + i, 900 + i, i)
    writer.close()
    mcap = tmp_path / "long" / "long_0.mcap"
    size = mcap.stat().st_size
    os.truncate(mcap, size - 300_000)  # the summary and the last chunks: a kill -9
    tracemalloc.start()
    try:
        report = recover(tmp_path / "long", output=tmp_path / "out")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    kept = sum(1 for m in read_messages(tmp_path / "out", strict=True) if m.data == payload)
    assert kept == report.messages and 15_000 < kept < 20_000
    # Our 256-KB chunk and its copy, and the writer's own chunk of 1 MB: not the file.
    assert peak < size / 3, f"recovering a {size}-byte bag peaked at {peak} bytes"
