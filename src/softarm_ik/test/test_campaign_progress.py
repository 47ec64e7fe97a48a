"""The collector's bookkeeping without ROS: frame states, pause reasons, the redo list."""

from __future__ import annotations

import numpy as np
import pytest

from softarm_common.errors import ConfigError
from softarm_ik.data.progress import (
    Campaign,
    CampaignStoppedError,
    Evidence,
    FrameState,
    HealthLimits,
    StateSample,
    assess,
)
from softarm_ik.data.validity import FrameRules

S = 1_000_000_000
P = 3 * S
CMD = np.full(6, 100.0)


def state(ns: int, *, enabled: bool = True, status: int = 0, applied=CMD, measured=None):
    measured = applied if measured is None else measured
    return StateSample(ns, enabled, status, "detail", tuple(applied), tuple(measured))


def feed(evidence: Evidence, start: int, end: int, **kwargs) -> None:
    """States at 10 Hz and poses at 20 Hz over (start, end]."""
    for ns in range(start + S // 10, end + 1, S // 10):
        evidence.add_state(state(ns, **kwargs))
    for ns in range(start + S // 20, end + 1, S // 20):
        evidence.add_pose(ns)


def test_frames_go_pending_settling_done_and_a_failed_one_is_redone_first() -> None:
    campaign = Campaign(0, 3, P)
    evidence = Evidence()
    assert campaign.next_frame() == 0 and campaign.total == 3
    first = campaign.begin(0, 0, CMD)
    assert first.state is FrameState.SETTLING and first.end_ns == P
    feed(evidence, 0, P)
    assert campaign.judgeable(P - 1, 0.0, evidence) == []  # not ended yet
    (ready,) = campaign.judgeable(P, 0.0, evidence)
    campaign.resolve(ready, evidence.judge(campaign.rules, ready, P))
    assert ready.state is FrameState.DONE and campaign.done == {0}
    # Frame 1 is vented half-way: failed, and goes out again before frame 2.
    second = campaign.begin(1, P, CMD)
    feed(evidence, P, 2 * P, enabled=False, status=1)
    (ready,) = campaign.judgeable(2 * P, 0.0, evidence)
    verdict = evidence.judge(campaign.rules, ready, P)
    assert verdict is not None and verdict.reason == "valves_not_enabled"
    campaign.resolve(ready, verdict)
    assert second.state is FrameState.FAILED and campaign.redo == [1]
    assert campaign.next_frame() == 1
    campaign.begin(1, 2 * P, CMD)
    assert campaign.next_frame() == 2 and campaign.remaining == 2
    report = campaign.report("running", now_ns=2 * P, wall_s=1.0)
    assert report["failed_by_reason"] == {"valves_not_enabled": 1}
    assert report["failed"][0]["command_stamp_ns"] == P and report["redone_frames"] == 1
    assert report["arm_time_lost_s"] == 3.0
    assert report["stopped_reason"] == ""
    campaign.stop("the system clock stepped +30.0 s")
    stopped = campaign.report("stopped", now_ns=2 * P, wall_s=1.0)
    assert stopped["stopped_reason"] == "the system clock stepped +30.0 s"


def test_evidence_is_awaited_then_judged_on_what_came() -> None:
    campaign = Campaign(0, 1, P, evidence_wait_s=0.5)
    evidence = Evidence()
    attempt = campaign.begin(0, 0, CMD)
    feed(evidence, 0, P - S // 2)  # nothing stamped at or after the end yet
    assert campaign.judgeable(P, 10.0, evidence) == []
    assert campaign.judgeable(P, 10.4, evidence) == []
    (ready,) = campaign.judgeable(P, 10.5, evidence)  # waited long enough
    verdict = evidence.judge(campaign.rules, ready, P)
    assert ready is attempt and verdict is None  # the pose 0.5 s old is fresh enough


def test_a_frame_failing_max_attempts_times_stops_the_campaign() -> None:
    campaign = Campaign(0, 2, P, max_attempts=2)
    evidence = Evidence()
    for i in range(2):
        attempt = campaign.begin(0, i * P, CMD)
        feed(evidence, i * P, (i + 1) * P, measured=CMD - 40.0)
        verdict = evidence.judge(FrameRules(), attempt, P)
        assert verdict.reason == "pressure_off_command"
        if i == 0:
            campaign.resolve(attempt, verdict)
    with pytest.raises(CampaignStoppedError, match="frame 0 failed 2 times"):
        campaign.resolve(attempt, verdict)
    assert campaign.next_frame() is None and not campaign.finished


def test_assess_names_each_reason_to_pause() -> None:
    limits = HealthLimits(state_timeout_s=1.0, pose_timeout_s=1.0)
    now = 10 * S
    assert assess(now, limits, state(now - S // 2), now - S // 10, 0) == []
    reasons = {
        (p.reason, p.level) for p in assess(now, limits, state(now - 2 * S), now - 3 * S, 0)
    }
    assert reasons == {("valve_state_silent", "ERROR"), ("mocap_stale", "WARN")}
    for status, reason in [(1, "vented_watchdog"), (2, "vented_command"), (3, "device_error")]:
        (problem,) = assess(now, limits, state(now, enabled=False, status=status), now, 0)
        assert problem.reason == reason and problem.since_ns == now
    (problem,) = assess(now, limits, state(now, status=4), now, 0)
    assert problem.reason == "estop"
    assert assess(now, limits, None, now, now - S // 2) == []  # just started watching
    (problem,) = assess(now, limits, None, now, now - 2 * S)
    assert problem.reason == "valve_state_silent" and "none received" in problem.detail
    assert assess(now, limits, None, None, now, watch_valves=False, watch_pose=False) == []


def test_pauses_keep_one_fault_per_reason_with_its_times() -> None:
    campaign = Campaign(0, 5, P)
    limits = HealthLimits()
    problems = assess(20 * S, limits, state(20 * S, enabled=False, status=1), 20 * S, 0)
    (fault,) = campaign.pause(problems, "t0")
    assert campaign.is_paused and fault.since_s == 20.0 and "vented_watchdog" in fault.line()
    assert campaign.pause(problems, "t1") == []  # the same reason again: no new fault
    (ended,) = campaign.clear([], 25 * S, "t2")
    assert ended.until_s == 25.0 and not campaign.is_paused
    report = campaign.report("running", now_ns=25 * S, wall_s=2.0)
    assert report["arm_time_paused_s"] == 5.0 and report["faults"][0]["reason"] == (
        "vented_watchdog"
    )


def test_resuming_names_exactly_what_is_left() -> None:
    campaign = Campaign(4, 10, P, redo=[1])
    assert campaign.next_frame() == 1 and campaign.total == 7
    evidence = Evidence()
    a = campaign.begin(1, 0, CMD)
    campaign.begin(4, P, CMD)
    feed(evidence, 0, 2 * P)
    campaign.resolve(a, evidence.judge(campaign.rules, a, P))
    # Frame 1 done, frame 4 in flight, 5 to 9 not sent: redo 4, start at 5.
    assert campaign.resume_hint() == "start_frame:=5 redo_frames:=[4]"
    with pytest.raises(ConfigError, match="redo_frames"):
        Campaign(4, 10, P, redo=[6])


def test_the_next_command_cuts_a_frame_short() -> None:
    campaign = Campaign(0, 2, P)
    first = campaign.begin(0, 0, CMD)
    campaign.begin(1, P - S, CMD)  # late clock: the next went out a second early
    assert first.end_ns == P - S
