"""The recorder node: nothing lost on SIGINT/SIGTERM, kill -9 then recover, losses counted."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rosbags.rosbag2 import Reader

import bagrecord
from harness import Probe, diag_values, executable, wait_until
from softarm_bag import RECORDING_END_KEY, BagMetadata, read_messages, recover

TOPIC = "/softarm/pressure_command"


def start_recorder(launch, tmp_path, name: str, **params):
    return bagrecord.start_recorder(launch, tmp_path, name, [TOPIC], **params)


#: The publishers ``connect`` made in the running test, with their probes.
_connected: list[tuple[Probe, object]] = []


@pytest.fixture(autouse=True)
def _publishers_end_with_their_test():
    """A later test's recorder must not subscribe on an old publisher before its own.

    It would, and the new publisher could then match the recorder's reader before the
    reader matched it; a volatile reader skips what was sent in between (message 0).
    """
    yield
    while _connected:
        probe, publisher = _connected.pop()
        if probe.context.ok():  # a probe of the test's own is closed already
            probe.node.destroy_publisher(publisher)


def connect(probe: Probe, recorder, depth: int = 1000):
    from softarm_msgs.msg import PressureCommand

    publisher = probe.publisher(PressureCommand, TOPIC, QoSProfile(depth=depth))
    _connected.append((probe, publisher))
    recorder.wait_for_log(f"recording {TOPIC}")
    probe.wait_for_subscribers(publisher)
    return publisher


def command(i: int):
    from softarm_msgs.msg import PressureCommand

    message = PressureCommand()
    message.header.stamp.sec = i
    message.pressure_kpa = [float(i % 250)] * 6
    return message


def stamps(bag) -> list[int]:
    from rclpy.serialization import deserialize_message

    from softarm_msgs.msg import PressureCommand

    return [
        deserialize_message(m.data, PressureCommand).header.stamp.sec
        for m in read_messages(bag, [TOPIC])
    ]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_mid_stream_loses_nothing_received(launch, probe, tmp_path, signum) -> None:
    recorder = start_recorder(launch, tmp_path, "sig")
    publisher = connect(probe, recorder)
    published: list[float] = []
    stop = threading.Event()

    def publish() -> None:
        i = 0
        while not stop.is_set():
            publisher.publish(command(i))
            published.append(time.monotonic())
            i += 1
            time.sleep(0.0005)

    thread = threading.Thread(target=publish)
    thread.start()
    wait_until(lambda: len(published) > 1500, 20, "1500 messages published")
    signalled = time.monotonic()
    assert recorder.stop(signum) == 0  # while the stream still runs
    stop.set()
    thread.join()
    got = stamps(tmp_path / "sig")
    # Every message up to the end is there, in order, none missing in between.
    assert got == list(range(len(got)))
    settled = sum(1 for t in published if t < signalled - 0.2)
    assert len(got) >= settled > 1000
    info = BagMetadata.read(tmp_path / "sig")
    assert info.message_count == len(got)
    assert json.loads(info.custom_data["softarm_lost_messages"]) == {TOPIC: 0}
    with Reader(tmp_path / "sig") as reader:  # complete: the strict reader opens it
        assert reader.message_count == len(got)


def test_kill_9_then_recover_keeps_every_flushed_chunk(launch, probe, tmp_path) -> None:
    recorder = start_recorder(launch, tmp_path, "killed", chunk_flush_s=0.2)
    publisher = connect(probe, recorder)
    for i in range(400):
        publisher.publish(command(i))
        time.sleep(0.0005)
    mcap = tmp_path / "killed" / "killed_0.mcap"
    # Flushed: the file holds all 400 messages in whole chunks (no summary yet).
    wait_until(lambda: len(stamps_quiet(tmp_path / "killed")) == 400, 20, "400 messages flushed")
    recorder.send(signal.SIGKILL)
    recorder.wait(10)
    size = mcap.stat().st_size
    done = subprocess.run(
        [str(executable("softarm_bag", "bag_recover")), str(tmp_path / "killed")],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    assert "400 messages" in done.stdout and "rewrote killed_0.mcap" in done.stdout
    assert recover(tmp_path / "killed").rewritten == {}  # complete now
    assert mcap.stat().st_size > size  # summary and indexes added
    with Reader(tmp_path / "killed") as reader:
        assert reader.message_count == 400
        assert [c.msgtype for c in reader.connections] == ["softarm_msgs/msg/PressureCommand"]
    assert stamps(tmp_path / "killed") == list(range(400))
    assert "softarm_arm_config" in BagMetadata.read(tmp_path / "killed").custom_data


def stamps_quiet(bag) -> list[int]:
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return stamps(bag)


def test_losses_are_counted_per_topic_in_metadata_and_diagnostics(launch, tmp_path) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    probe = Probe("lossy_publisher")  # its own node: one publisher on the topic
    try:
        diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
        # A one-deep subscription and a burst: the middleware must drop some.
        recorder = start_recorder(launch, tmp_path, "lossy", queue_depth=1)
        publisher = connect(probe, recorder)
        sent = 4000
        for i in range(sent):
            publisher.publish(command(i))
        check_losses(recorder, diagnostics, tmp_path, sent)
    finally:
        probe.close()


def check_losses(recorder, diagnostics, tmp_path, sent: int) -> None:

    def lost_reported(array) -> bool:
        return any(
            kv.key == f"{TOPIC} lost" and int(kv.value) > 0
            for status in array.status
            if status.name.endswith("recorder")
            for kv in status.values
        )

    diagnostics.wait(lost_reported, timeout=20)
    wait_until(lambda: settled(diagnostics), 20, "the burst recorded")
    assert recorder.stop() == 0
    got = stamps(tmp_path / "lossy")
    lost = json.loads(BagMetadata.read(tmp_path / "lossy").custom_data["softarm_lost_messages"])
    assert 0 < lost[TOPIC] < sent
    # Counted from the first message seen (what came before it was never this recorder's).
    assert lost[TOPIC] + len(got) == sent - got[0]
    assert got == sorted(got) and got[-1] == sent - 1


def settled(diagnostics) -> bool:
    """The recorder's last two reports show the same count: the burst is over."""
    counts = [
        {kv.key: kv.value for kv in status.values}.get(f"{TOPIC} messages")
        for array in diagnostics.messages
        for status in array.status
        if status.name.endswith("recorder")
    ]
    return len(counts) >= 2 and counts[-1] == counts[-2]


def test_an_unwritable_output_is_a_clear_error(launch, tmp_path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    recorder = launch.node(
        "softarm_bag", "recorder", params={"output_dir": str(blocker), "name": "b"}
    )
    assert recorder.wait(20) == 2
    assert f"cannot write bag file {blocker}/b" in recorder.log()


def test_every_topic_of_known_type_new_ones_found_and_splits_drop_nothing(
    launch, probe, tmp_path
) -> None:
    from std_msgs.msg import String

    recorder = launch.node(
        "softarm_bag",
        "recorder",
        params={
            "output_dir": str(tmp_path),
            "name": "all",
            "exclude": ["/rosout", "/parameter_events", "/diagnostics"],
            "discovery_period_s": 0.2,
            "split_duration_s": 0.5,
            "compression": "zstd",
        },
    )
    recorder.wait_for_log("every topic of known type")
    commands = connect(probe, recorder)
    for i in range(300):
        commands.publish(command(i))
        time.sleep(0.005)
    # A topic that appears while recording is found and recorded too.
    chatter = probe.publisher(String, "/chatter", QoSProfile(depth=100))
    recorder.wait_for_log("recording /chatter")
    probe.wait_for_subscribers(chatter)
    for i in range(50):
        chatter.publish(String(data=f"hello {i}"))
        time.sleep(0.005)
    time.sleep(0.5)
    assert recorder.stop() == 0
    info = BagMetadata.read(tmp_path / "all")
    assert len(info.files) >= 3  # split every 0.5 s of log time
    assert set(info.topics) == {TOPIC, "/chatter"}
    assert stamps(tmp_path / "all") == list(range(300))  # nothing dropped at the splits
    with Reader(tmp_path / "all") as reader:
        texts = [bytes(raw) for c, _t, raw in reader.messages() if c.topic == "/chatter"]
    assert len(texts) == 50 and b"hello 49" in texts[-1]


def test_taken_by_timer_each_message_keeps_its_receive_time_and_arrival_order(
    launch, probe, tmp_path
) -> None:
    from std_msgs.msg import String

    chatter_topic = "/softarm/chatter"
    # Taken twice a second: the time of the take would be up to 0.5 s late.
    recorder = bagrecord.start_recorder(
        launch, tmp_path, "timed", [TOPIC, chatter_topic], take_period_s=0.5
    )
    commands = connect(probe, recorder)
    chatter = probe.publisher(String, chatter_topic, QoSProfile(depth=1000))
    recorder.wait_for_log(f"recording {chatter_topic}")
    probe.wait_for_subscribers(chatter)
    for i in range(200):
        commands.publish(command(i))
        chatter.publish(String(data=str(i)))
        time.sleep(0.01)
    assert recorder.stop() == 0
    messages = list(read_messages(tmp_path / "timed"))
    assert len(messages) == 400
    # Alternating, as published: the takes, topic by topic, were put back in order.
    assert [m.topic for m in messages] == [TOPIC, chatter_topic] * 200
    log_times = [m.log_time_ns for m in messages]
    assert log_times == sorted(log_times)
    # Stamped on receipt (within milliseconds of the publish), not at the take.
    delays_ms = sorted((m.log_time_ns - m.publish_time_ns) * 1e-6 for m in messages)
    assert delays_ms[0] >= 0
    assert delays_ms[len(delays_ms) // 2] < 20, delays_ms


def test_under_sim_time_each_message_is_stamped_with_the_clock_it_arrived_at(
    launch, probe, tmp_path
) -> None:
    from rosgraph_msgs.msg import Clock

    # Taken twice a second, while the simulated clock moves on every 20 ms: the clock
    # at the take would stamp several messages alike.
    recorder = start_recorder(launch, tmp_path, "sim", use_sim_time=True, take_period_s=0.5)
    commands = connect(probe, recorder)
    clock = probe.publisher(Clock, "/clock", QoSProfile(depth=100))
    # The node clock's subscription and the take timer's.
    wait_until(lambda: clock.get_subscription_count() >= 2, 20, "the recorder on /clock")
    # A reader may drop what comes before it has matched the writer back: tick a while.
    warm_up = Clock()
    warm_up.clock.sec = 1000
    for _ in range(50):
        clock.publish(warm_up)
        time.sleep(0.01)
    for k in range(1, 41):
        tick = Clock()
        tick.clock.sec = 1000 + k
        clock.publish(tick)
        time.sleep(0.01)
        commands.publish(command(k))
        time.sleep(0.01)
    assert recorder.stop() == 0
    messages = list(read_messages(tmp_path / "sim", [TOPIC]))
    assert stamps(tmp_path / "sim") == list(range(1, 41))
    assert [m.log_time_ns for m in messages] == [(1000 + k) * 10**9 for k in range(1, 41)]


def test_a_disk_below_min_free_mb_is_refused_before_any_bag(launch, tmp_path) -> None:
    recorder = launch.node(
        "softarm_bag",
        "recorder",
        params={"output_dir": str(tmp_path / "bags"), "min_free_mb": 1e9},
    )
    assert recorder.wait(30) == 2
    log = recorder.log()
    assert f"MB free on the disk of {tmp_path / 'bags'}, below min_free_mb 1e+09" in log
    assert "Traceback" not in log
    assert not (tmp_path / "bags").exists()


def test_the_bag_is_finished_whole_when_free_space_falls_below_min_free_mb(
    launch, probe, tmp_path
) -> None:
    recorder = start_recorder(
        launch, tmp_path, "disk", diagnostics_period_s=0.2, chunk_flush_s=0.2
    )
    publisher = connect(probe, recorder)
    for i in range(300):
        publisher.publish(command(i))
    recorder.wait_for_log("recording /softarm/pressure_command")
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics")
    diagnostics.wait(
        lambda a: (
            diag_values(a).get(f"{TOPIC} messages") == "300"
            and float(diag_values(a)["disk free MB"]) > 0
        ),
        timeout=20,
    )
    # The disk here has room: raising the floor above its free space is the disk filling.
    request = SetParameters.Request(
        parameters=[Parameter("min_free_mb", Parameter.Type.DOUBLE, 1e9).to_parameter_msg()]
    )
    assert probe.call(SetParameters, "/recorder/set_parameters", request).results[0].successful
    assert recorder.wait(30) == 2
    log = recorder.log()
    assert "finishing the bag before the disk fills:" in log
    assert "below min_free_mb 1e+09" in log and "Traceback" not in log
    info = BagMetadata.read(tmp_path / "disk")  # metadata written: the bag is complete
    ended = info.custom_data[RECORDING_END_KEY]  # the bag says why it ends there
    assert ended.startswith("bag finished before the disk filled: ") and "1e+09" in ended
    with Reader(tmp_path / "disk") as reader:
        assert reader.message_count == info.message_count
    assert stamps(tmp_path / "disk") == list(range(300))
