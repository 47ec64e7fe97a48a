"""A campaign's bookkeeping without ROS: which frames happened, why it pauses, what to redo.

The collector sends *attempts*: frame ``k`` of the seeded schedule, commanded at a
time. An attempt is SETTLING from its command until its evidence is in (a
``valve_state`` and a tip pose stamped at or after its end, or ``evidence_wait_s`` of
wall time after its end), then DONE or FAILED by ``softarm_ik.data.validity.judge``
on the ``valve_state`` and ``tip_pose`` messages received (``Evidence``). A frame not
yet sent is PENDING. A failed frame goes on the redo list and is sent again, before
any new frame, at the next slot; ``max_attempts`` failures of one frame stop the
campaign. Since every attempt is judged on its own messages by the dataset's own
rules, the dataset keeps exactly the attempts the collector counted done.

``assess`` says whether the rig can run a frame now: valves enabled with status OK and
``valve_state`` fresh, tip poses fresh. Anything else is a ``Problem``; the collector
pauses on it (``Campaign.pause``), keeps one ``Fault`` per reason with its times, and
resumes when ``assess`` is clean again (``Campaign.resume``). ``Campaign.report`` is the
campaign report: frames done, redone, failed attempts by reason, arm time lost, faults.
"""

from __future__ import annotations

import enum
from collections import Counter, deque
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from softarm_common.errors import ConfigError
from softarm_ik.data.validity import (
    STATUS_NAMES,
    EndPose,
    FrameRules,
    ValveStates,
    Verdict,
    judge,
)

_NS = 1_000_000_000


class FrameState(enum.Enum):
    """Where one frame (or one attempt at it) stands."""

    PENDING = "pending"
    SETTLING = "settling"
    DONE = "done"
    FAILED = "failed"


#: Why the collector pauses, with the log level it says it at.
PAUSE_REASONS: dict[str, tuple[str, str]] = {
    "valve_state_silent": ("ERROR", "no valve_state: the valve bridge stalled or is gone"),
    "valves_disabled": ("WARN", "valves not enabled"),
    "vented_watchdog": ("WARN", "valves vented by the bridge's watchdog"),
    "vented_command": ("WARN", "valves vented on request"),
    "device_error": ("ERROR", "valve board failure"),
    "estop": ("ERROR", "emergency stop"),
    "mocap_stale": ("WARN", "no fresh tip pose"),
    "recorder_lost": ("ERROR", "the recorder stopped recording the campaign topics"),
}

#: ``valve_state.status`` to pause reason (OK with enabled false is ``valves_disabled``).
_STATUS_REASONS = {
    1: "vented_watchdog",
    2: "vented_command",
    3: "device_error",
    4: "estop",
}


@dataclass(frozen=True)
class StateSample:
    """The parts of one ``valve_state`` message the collector judges."""

    stamp_ns: int
    enabled: bool
    status: int
    detail: str
    commanded_kpa: tuple[float, ...]
    measured_kpa: tuple[float, ...]


@dataclass(frozen=True)
class Problem:
    """A reason the rig cannot run a frame now, and since when (node clock, ns)."""

    reason: str
    detail: str
    since_ns: int

    @property
    def level(self) -> str:
        """WARN or ERROR."""
        return PAUSE_REASONS[self.reason][0]


@dataclass(frozen=True)
class HealthLimits:
    """How fresh the evidence must be for the rig to count as running."""

    #: Longest gap in ``valve_state`` before the bridge counts as silent, s.
    state_timeout_s: float = 1.0
    #: Longest gap in ``tip_pose`` before the mocap counts as stale, s.
    pose_timeout_s: float = 1.0


def assess(
    now_ns: int,
    limits: HealthLimits,
    state: StateSample | None,
    last_pose_ns: int | None,
    since_ns: int,
    *,
    watch_valves: bool = True,
    watch_pose: bool = True,
) -> list[Problem]:
    """What stops a frame at ``now_ns``; ``since_ns``: when watching began (no message yet)."""
    problems = []
    if watch_valves:
        last = since_ns if state is None else max(state.stamp_ns, since_ns)
        if now_ns - last > limits.state_timeout_s * _NS:
            what = (
                "none received" if state is None else f"last stamped {state.stamp_ns / _NS:.3f} s"
            )
            problems.append(
                Problem(
                    "valve_state_silent",
                    f"no valve_state for {(now_ns - last) / _NS:.1f} s ({what})",
                    last,
                )
            )
        elif state is not None and (state.status != 0 or not state.enabled):
            reason = _STATUS_REASONS.get(state.status, "valves_disabled")
            name = STATUS_NAMES.get(state.status, str(state.status))
            problems.append(Problem(reason, f"{name}: {state.detail}", state.stamp_ns))
    if watch_pose:
        last = since_ns if last_pose_ns is None else max(last_pose_ns, since_ns)
        if now_ns - last > limits.pose_timeout_s * _NS:
            problems.append(
                Problem("mocap_stale", f"no tip pose for {(now_ns - last) / _NS:.1f} s", last)
            )
    return problems


@dataclass
class Attempt:
    """One command of the campaign: frame ``frame``'s ``number``-th try."""

    frame: int
    number: int
    start_ns: int
    planned_end_ns: int
    command_kpa: np.ndarray
    state: FrameState = FrameState.SETTLING
    #: When the next command cut it short (None: it ran its whole period).
    cut_ns: int | None = None
    verdict: Verdict | None = None
    #: Wall time (any monotonic clock, s) when its end was first seen to have passed.
    ended_wall_s: float | None = None

    @property
    def end_ns(self) -> int:
        """``min(start + period, next command)``: the dataset's frame end."""
        return (
            self.planned_end_ns if self.cut_ns is None else min(self.planned_end_ns, self.cut_ns)
        )


class Evidence:
    """The ``valve_state`` and valid ``tip_pose`` stamps received lately, to judge attempts."""

    def __init__(self) -> None:
        self.states: deque[StateSample] = deque()
        self.pose_ns: deque[int] = deque()

    @property
    def last_state(self) -> StateSample | None:
        """The newest ``valve_state`` (by arrival)."""
        return self.states[-1] if self.states else None

    @property
    def last_pose_ns(self) -> int | None:
        """The newest valid pose's stamp (by arrival)."""
        return self.pose_ns[-1] if self.pose_ns else None

    def add_state(self, sample: StateSample) -> None:
        """Keep one ``valve_state``."""
        self.states.append(sample)

    def add_pose(self, stamp_ns: int) -> None:
        """Keep one valid tip pose's stamp."""
        self.pose_ns.append(int(stamp_ns))

    def forget_before(self, stamp_ns: int) -> None:
        """Drop what no attempt still settling can need (stamped before ``stamp_ns``).

        The newest of each is kept: it says how fresh the stream is.
        """
        while len(self.states) > 1 and self.states[0].stamp_ns < stamp_ns:
            self.states.popleft()
        while len(self.pose_ns) > 1 and self.pose_ns[0] < stamp_ns:
            self.pose_ns.popleft()

    def complete(self, attempt: Attempt, *, valves: bool = True, pose: bool = True) -> bool:
        """Whether a state and a pose stamped at or after the attempt's end have come."""
        end = attempt.end_ns
        state_in = not valves or any(s.stamp_ns >= end for s in reversed(self.states))
        pose_in = not pose or any(p >= end for p in reversed(self.pose_ns))
        return state_in and pose_in

    def judge(
        self,
        rules: FrameRules,
        attempt: Attempt,
        period_ns: int,
        *,
        valves: bool = True,
        pose: bool = True,
    ) -> Verdict | None:
        """``validity.judge`` on what was received."""
        states = ValveStates.of(
            [
                (s.stamp_ns, s.enabled, s.status, s.commanded_kpa, s.measured_kpa)
                for s in self.states
            ]
        )
        poses = np.sort(np.fromiter(self.pose_ns, dtype=np.int64, count=len(self.pose_ns)))
        return judge(
            rules,
            start_ns=attempt.start_ns,
            end_ns=attempt.end_ns,
            period_ns=period_ns,
            command_kpa=attempt.command_kpa,
            states=states,
            end_pose=EndPose.last_of(poses, attempt.end_ns),
            check_valves=valves,
            check_pose=pose,
        )


@dataclass
class Fault:
    """One pause's reason with its times (node clock s; wall as the caller gives it)."""

    reason: str
    level: str
    detail: str
    since_s: float
    wall_since: str
    until_s: float | None = None
    wall_until: str | None = None

    def line(self) -> str:
        """One line for the log."""
        end = "" if self.until_s is None else f" until {self.until_s:.3f} s"
        return (
            f"{self.reason} ({PAUSE_REASONS[self.reason][1]}) since arm time "
            f"{self.since_s:.3f} s ({self.wall_since}){end}: {self.detail}"
        )


class CampaignStoppedError(Exception):
    """The campaign cannot go on; the message says why."""


@dataclass
class Campaign:
    """Frames ``start_frame`` to ``n_frames - 1`` (``redo`` first), attempt by attempt."""

    start_frame: int
    n_frames: int
    period_ns: int
    rules: FrameRules = field(default_factory=FrameRules)
    redo: list[int] = field(default_factory=list)
    max_attempts: int = 3
    evidence_wait_s: float = 0.5
    #: Names this collector run in its reports: a run whose recorder was replaced writes
    #: one bag per recorder, and the dataset joins their reports by it.
    run: str = ""
    #: The schedule the commands follow (``CollectionConfig`` and seed), for the report:
    #: a bag then says how its commands were drawn, down to their noise.
    collection: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not 0 <= self.start_frame <= self.n_frames:
            raise ConfigError(f"start_frame {self.start_frame} must be in [0, n_frames]")
        bad = [k for k in self.redo if not 0 <= k < self.start_frame]
        if bad:
            raise ConfigError(
                f"redo_frames {bad} must be frames before start_frame {self.start_frame}"
            )
        if self.max_attempts < 1:
            raise ConfigError(f"max_attempts must be >= 1, got {self.max_attempts}")
        self.redo = sorted(set(self.redo))
        self._first_redo = list(self.redo)
        self._next_new = self.start_frame
        self.done: set[int] = set()
        self.attempts: list[Attempt] = []
        self._settling: list[Attempt] = []
        self.tries: Counter[int] = Counter()
        self.faults: list[Fault] = []
        self.paused: dict[str, Fault] = {}
        self.stopped: str | None = None
        self.total = len(self.redo) + self.n_frames - self.start_frame

    # ----- what to send
    def next_frame(self) -> int | None:
        """The frame to send at the next slot (a redo first), or None."""
        if self.stopped is not None:
            return None
        if self.redo:
            return self.redo[0]
        return self._next_new if self._next_new < self.n_frames else None

    def begin(self, frame: int, start_ns: int, command_kpa: np.ndarray) -> Attempt:
        """Record that ``frame``'s command went out at ``start_ns``."""
        if frame != self.next_frame():
            raise RuntimeError(f"frame {frame} is not the next one ({self.next_frame()})")
        if self.redo and self.redo[0] == frame:
            self.redo.pop(0)
        else:
            self._next_new += 1
        for previous in self.settling:
            if previous.cut_ns is None:
                previous.cut_ns = int(start_ns)
        self.tries[frame] += 1
        attempt = Attempt(
            frame,
            self.tries[frame],
            int(start_ns),
            int(start_ns) + self.period_ns,
            np.asarray(command_kpa, dtype=float),
        )
        self.attempts.append(attempt)
        self._settling.append(attempt)
        return attempt

    # ----- judging
    @property
    def settling(self) -> list[Attempt]:
        """Attempts sent and not judged yet, oldest first."""
        return list(self._settling)

    def judgeable(
        self,
        now_ns: int,
        wall_s: float,
        evidence: Evidence,
        *,
        valves: bool = True,
        pose: bool = True,
    ) -> list[Attempt]:
        """Settling attempts whose end has passed and whose evidence is in (or waited for).

        ``valves`` and ``pose`` say which evidence is watched (none: judge at the end).
        """
        out = []
        for attempt in self.settling:
            if now_ns < attempt.end_ns:
                break
            if attempt.ended_wall_s is None:
                attempt.ended_wall_s = wall_s
            waited = wall_s - attempt.ended_wall_s >= self.evidence_wait_s
            if evidence.complete(attempt, valves=valves, pose=pose) or waited:
                out.append(attempt)
            else:
                break  # judge in order
        return out

    def resolve(self, attempt: Attempt, verdict: Verdict | None) -> None:
        """Mark ``attempt`` DONE (no verdict) or FAILED (redo it, or stop after too many)."""
        attempt.verdict = verdict
        self._settling.remove(attempt)
        if verdict is None:
            attempt.state = FrameState.DONE
            self.done.add(attempt.frame)
            return
        attempt.state = FrameState.FAILED
        if self.tries[attempt.frame] >= self.max_attempts:
            self.stopped = (
                f"frame {attempt.frame} failed {self.tries[attempt.frame]} times "
                f"(max_attempts {self.max_attempts}); last: {verdict.reason}: {verdict.detail}"
            )
            raise CampaignStoppedError(self.stopped)
        self.redo = sorted({*self.redo, attempt.frame})

    # ----- pausing
    def pause(self, problems: list[Problem], wall: str) -> list[Fault]:
        """Pause on ``problems`` (or keep paused); return the faults that are new."""
        new = []
        for problem in problems:
            if problem.reason in self.paused:
                self.paused[problem.reason].detail = problem.detail
                continue
            fault = Fault(
                problem.reason, problem.level, problem.detail, problem.since_ns / _NS, wall
            )
            self.paused[problem.reason] = fault
            self.faults.append(fault)
            new.append(fault)
        return new

    def clear(self, problems: list[Problem], now_ns: int, wall: str) -> list[Fault]:
        """End the faults whose reason is no longer among ``problems``; return them."""
        current = {p.reason for p in problems}
        ended = []
        for reason in [r for r in self.paused if r not in current]:
            fault = self.paused.pop(reason)
            fault.until_s, fault.wall_until = now_ns / _NS, wall
            ended.append(fault)
        return ended

    @property
    def is_paused(self) -> bool:
        """Whether any fault is open."""
        return bool(self.paused)

    def stop(self, why: str) -> None:
        """Give up: the campaign cannot go on."""
        self.stopped = why

    # ----- progress
    @property
    def finished(self) -> bool:
        """Every frame done and nothing in flight."""
        return self.next_frame() is None and not self.settling and self.stopped is None

    @property
    def remaining(self) -> int:
        """Frames not done yet (redos included)."""
        return self.total - len(self.done)

    def resume_hint(self) -> str:
        """The parameters that resume this campaign exactly where it is."""
        tried = set(self._first_redo) | set(range(self.start_frame, self._next_new))
        redo = sorted(tried - self.done)
        return f"start_frame:={self._next_new} redo_frames:={redo}"

    def report(self, outcome: str, *, now_ns: int, wall_s: float) -> dict[str, Any]:
        """The campaign report (JSON-ready)."""
        failed = [a for a in self.attempts if a.state is FrameState.FAILED]
        by_reason = Counter(a.verdict.reason for a in failed if a.verdict is not None)
        fault_spans = [
            (round(f.since_s * _NS), now_ns if f.until_s is None else round(f.until_s * _NS))
            for f in self.faults
        ]
        attempt_spans = [(a.start_ns, a.end_ns) for a in failed]
        redone = sorted({a.frame for a in failed})
        return {
            "outcome": outcome,
            # Why a stopped campaign stopped, as its ERROR line says; "" unless stopped.
            "stopped_reason": self.stopped or "",
            "frames": {
                "start_frame": self.start_frame,
                "n_frames": self.n_frames,
                "total": self.total,
                "done": len(self.done),
                "remaining": self.remaining,
            },
            "attempts": len(self.attempts),
            "redone_frames": len(redone),
            "failed_by_reason": dict(sorted(by_reason.items())),
            "failed": [
                {
                    "frame": a.frame,
                    "attempt": a.number,
                    "command_stamp_ns": a.start_ns,
                    "reason": a.verdict.reason if a.verdict else "",
                    "detail": a.verdict.detail if a.verdict else "",
                }
                for a in failed
            ],
            "arm_time_lost_s": round(_union_ns(fault_spans + attempt_spans) / _NS, 3),
            "arm_time_paused_s": round(_union_ns(fault_spans) / _NS, 3),
            "wall_time_s": round(wall_s, 3),
            "faults": [asdict(f) for f in self.faults],
            "resume": self.resume_hint() if outcome != "complete" else "",
            "run": self.run,
            "collection": self.collection,
        }


def _union_ns(spans: list[tuple[int, int]]) -> int:
    """Length of the union of ``(start, end)`` spans, ns (overlaps counted once)."""
    total, end = 0, None
    for lo, hi in sorted(spans):
        if end is None or lo > end:
            total += max(hi - lo, 0)
            end = hi
        elif hi > end:
            total += hi - end
            end = hi
    return total
