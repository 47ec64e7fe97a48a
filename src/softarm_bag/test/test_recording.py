"""ArrivalOrder: messages taken topic by topic go out in arrival order; default bag names."""

from __future__ import annotations

import random
import struct
import time

import pytest

from softarm_bag.recording import ArrivalOrder, Taken


def taken(received_ns: int, topic: str) -> Taken:
    return (received_ns, topic, b"", {})


def test_a_message_that_arrived_during_a_take_waits_for_the_next() -> None:
    order = ArrivalOrder()
    # Take 1 begins at 100; 105 arrived after that, before /a's turn in the take.
    first = order.release([taken(90, "/a"), taken(105, "/a"), taken(95, "/b")], 100)
    assert [t[0] for t in first] == [90, 95]
    # 102 on /b arrived during take 1 after /b's turn: it comes in take 2, before 105.
    second = order.release([taken(150, "/a"), taken(102, "/b")], 200)
    assert [(t[0], t[1]) for t in second] == [(102, "/b"), (105, "/a"), (150, "/a")]
    assert order.release([], None) == []


def test_the_last_take_releases_everything_held() -> None:
    order = ArrivalOrder()
    assert order.release([taken(300, "/a"), taken(120, "/b")], 200) == [taken(120, "/b")]
    assert order.release([taken(250, "/b")], None) == [taken(250, "/b"), taken(300, "/a")]


def test_simulated_takes_of_three_topics_give_every_message_in_arrival_order() -> None:
    rng = random.Random(7)
    topics = ("/tip_pose", "/valve_state", "/pressure_command")
    arrivals = sorted((t, rng.choice(topics)) for t in rng.sample(range(1_000_000), 5000))
    order = ArrivalOrder()
    out: list[Taken] = []
    waiting = list(arrivals)
    began = 0
    while waiting:
        began += rng.randrange(5_000, 30_000)
        # Each topic's turn in the take comes a little after the take began: a message
        # is taken at the first turn of its topic at or after its arrival.
        turns, turn = {}, began
        for topic in topics:
            turn += rng.randrange(0, 3_000)
            turns[topic] = turn
        now = [m for m in waiting if m[0] <= turns[m[1]]]
        waiting = [m for m in waiting if m[0] > turns[m[1]]]
        rng.shuffle(now)  # the take's topic by topic order is not arrival order
        out += order.release([taken(t, s) for t, s in now], began)
    out += order.release([], None)
    assert [(t[0], t[1]) for t in out] == arrivals


def test_an_unnamed_bag_takes_the_next_free_name_of_its_second(tmp_path) -> None:
    from softarm_bag.recording import default_bag_name

    at = 1_798_120_940.7  # 2026-12-24 14:02:20 UTC
    assert default_bag_name(tmp_path, at) == "softarm_20261224_140220"
    (tmp_path / "softarm_20261224_140220").mkdir()
    (tmp_path / "softarm_20261224_140220_2").mkdir()
    assert default_bag_name(tmp_path, at) == "softarm_20261224_140220_3"
    assert default_bag_name(tmp_path, at + 1) == "softarm_20261224_140221"


def test_any_failure_of_the_writer_thread_stops_the_recording_with_its_reason(tmp_path) -> None:
    from softarm_bag import BagError, BagWriter, TopicInfo
    from softarm_bag.recording import Recording
    from softarm_common.qos import qos_profile

    class Breaks(BagWriter):
        def write(self, *args, **kwargs) -> None:
            raise struct.error("'Q' format requires 0 <= number <= 18446744073709551615")

    recording = Recording(Breaks(tmp_path / "bag"), flush_s=0.01)
    recording.add_topic(TopicInfo("/x", "std_msgs/msg/String", [qos_profile()]))
    recording.push("/x", b"\x00\x01\x00\x00\x01\x00\x00\x00\x00", 1, 1)
    deadline = time.monotonic() + 10
    while recording.error is None:
        assert time.monotonic() < deadline, "the thread's failure was never seen"
        time.sleep(0.01)
    assert isinstance(recording.error, BagError)
    assert "the bag writer failed: error: 'Q' format requires" in str(recording.error)
    assert isinstance(recording.error.__cause__, struct.error)
    with pytest.raises(BagError, match="the bag writer failed"):
        recording.close()
