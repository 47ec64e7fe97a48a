"""QoS profiles read from rosbag2 metadata, and the profile chosen to play or subscribe."""

import pytest

from softarm_common.qos import (
    QosError,
    QosSpec,
    parse_offered_qos,
    playback_qos,
    subscription_qos,
)

V9_TEXT = """
- history: keep_last
  depth: 5
  reliability: best_effort
  durability: transient_local
  deadline: {sec: 2147483647, nsec: 4294967295}
  lifespan: {sec: 9223372036, nsec: 854775807}
  liveliness: automatic
  liveliness_lease_duration: {sec: 0, nsec: 0}
  avoid_ros_namespace_conventions: false
"""


def test_version_9_strings_and_infinite_durations() -> None:
    (profile,) = parse_offered_qos(V9_TEXT, "here")
    assert profile == QosSpec(
        history="keep_last", depth=5, reliability="best_effort", durability="transient_local"
    )
    assert profile.deadline_ns is None and profile.lifespan_ns is None


def test_version_8_integers_and_finite_durations() -> None:
    v8 = [
        {
            "history": 1,
            "depth": 1,
            "reliability": 2,
            "durability": 2,
            "deadline": {"sec": 0, "nsec": 0},
            "lifespan": {"sec": 1, "nsec": 500},
            "liveliness": 1,
            "liveliness_lease_duration": {"sec": 0, "nsec": 0},
            "avoid_ros_namespace_conventions": False,
        }
    ]
    (profile,) = parse_offered_qos(v8, "here")
    assert (profile.reliability, profile.durability, profile.depth) == (
        "best_effort",
        "volatile",
        1,
    )
    assert profile.lifespan_ns == 1_000_000_500


@pytest.mark.parametrize("empty", [None, "", [], "[]\n"])
def test_nothing_recorded_is_no_profile(empty) -> None:
    assert parse_offered_qos(empty, "here") == []


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("- history: [1, 2]\n", "history"),
        ("{a: 1}", "expected a list"),
        ("- 3\n", "mapping"),
        ("- reliability: 17\n", "reliability 17"),
    ],
)
def test_bad_profiles_name_where_and_what(text: str, needle: str) -> None:
    with pytest.raises(QosError, match=needle) as error:
        parse_offered_qos(text, "bag/metadata.yaml: topic /x")
    assert "topic /x" in str(error.value)


def test_playback_keeps_one_publisher_profile_transient_local_included() -> None:
    latched = QosSpec(depth=1, durability="transient_local")
    assert playback_qos([latched, latched]) == latched
    assert playback_qos([]) == QosSpec()


def test_playback_of_disagreeing_publishers_offers_what_every_subscriber_accepts() -> None:
    mixed = [QosSpec(reliability="best_effort", depth=3), QosSpec(durability="transient_local")]
    chosen = playback_qos(mixed)
    assert (chosen.reliability, chosen.durability, chosen.depth) == (
        "reliable",
        "transient_local",
        10,
    )
    assert (
        playback_qos(
            [QosSpec(reliability="best_effort"), QosSpec(reliability="best_effort", depth=2)]
        ).reliability
        == "best_effort"
    )


def test_subscription_matches_every_publisher() -> None:
    assert subscription_qos([]).reliability == "best_effort"
    both = [QosSpec(), QosSpec(reliability="best_effort")]
    assert subscription_qos(both).reliability == "best_effort"
    latched = [QosSpec(durability="transient_local"), QosSpec(durability="transient_local")]
    assert subscription_qos(latched) == QosSpec(durability="transient_local")
    assert (
        subscription_qos([QosSpec(durability="transient_local"), QosSpec()]).durability
        == "volatile"
    )


def test_unknown_history_and_depth_0_from_discovery_play_as_keep_last_10() -> None:
    discovered = QosSpec(history="unknown", depth=0, durability="transient_local")
    assert playback_qos([discovered]) == QosSpec(durability="transient_local")
    assert playback_qos([QosSpec(history="keep_all", depth=0)]).history == "keep_all"
