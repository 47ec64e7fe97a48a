"""softarm topic list / echo / hz against a live publisher node."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from harness import executable

NODES = Path(__file__).parent / "nodes"


def softarm(*args: str) -> list[str]:
    return [str(executable("softarm_tools", "softarm")), *args]


def test_list_echo_and_hz_of_live_topics(launch) -> None:
    # topic_source: a best-effort stream at 20 Hz (a reliable subscriber would never
    # match it) and a latched String published once, before anyone listens.
    source = launch.script(NODES / "topic_source.py", namespace="/softarm")
    source.wait_for_log("publishing")
    # One at a time: Fast DDS processes started in the same instant on loopback
    # sometimes miss each other's discovery (seen here with four at once).
    listing = launch.command(softarm("topic", "list"))
    assert listing.wait(20) == 0
    assert "/softarm/pressure_stream [softarm_msgs/msg/PressureCommand]" in listing.log()
    assert "/softarm/latched [std_msgs/msg/String]" in listing.log()

    echo = launch.command(softarm("topic", "echo", "/softarm/pressure_stream", "-n", "2"))
    assert echo.wait(20) == 0
    documents = [d for d in echo.log().split("---\n") if d.strip()]
    assert len(documents) == 2
    first = yaml.safe_load(documents[0])
    assert first["pressure_kpa"] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.5]
    assert first["header"] == {
        "stamp": {"sec": 1_765_000_000, "nanosec": 1},
        "frame_id": "softarm_base",
    }

    latched = launch.command(softarm("topic", "echo", "/softarm/latched", "--once"))
    assert latched.wait(20) == 0
    assert yaml.safe_load(latched.log().split("---")[0]) == {"data": "hello: there"}

    rate = launch.command(softarm("topic", "hz", "/softarm/pressure_stream", "-n", "2"))
    assert rate.wait(20) == 0
    rates = [float(r) for r in re.findall(r"average rate: ([0-9.]+)", rate.log())]
    assert len(rates) == 2
    assert 16 < rates[-1] < 24, rate.log()
    assert "std dev:" in rate.log() and "window:" in rate.log()


def test_echo_without_a_publisher_names_the_topic_and_the_way_out(launch) -> None:
    echo = launch.command(softarm("topic", "echo", "/softarm/nothing_here", "--timeout", "0.5"))
    assert echo.wait(20) == 2
    log = echo.log()
    assert "topic /softarm/nothing_here: no publisher found in 0.5 s" in log
    assert "give its type" in log
