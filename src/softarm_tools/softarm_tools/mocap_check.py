"""``softarm mocap check``: what a VRPN server streams, and whether mocap_node's scale fits.

No ROS: it connects with the project's own VRPN client, listens for a few
seconds, and feeds every report through the same ``BodyTracker`` and
``WorldFrame`` mocap_node uses (so lost tracking is dropped and positions are
scaled and turned Z-up exactly as the node will). It then lists every body
with its rate and world position, the base-to-tip distance when both named
bodies stream, and a verdict: a base-to-tip distance this arm can have (0.05
to 1.0 m) means the scale is right; one a power of ten off names the
``position_scale`` that would make it right.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import TextIO

import numpy as np

from softarm_mocap.bodies import BodyTracker
from softarm_mocap.frames import WorldFrame, tip_in_base
from softarm_mocap.vrpn import ConnectionState, TrackerReport, VrpnClient
from softarm_mocap.vrpn.codec import sender_name

#: Base-to-tip distances this arm can have, metres (the arm is about 0.3 m long).
PLAUSIBLE_M = (0.05, 1.0)
#: Scale factors tried, in this order, when the distance is not plausible.
_FACTORS = (1e-3, 1e3, 1e-2, 1e2)
_UNITS = {0: "metres", -3: "millimetres", -2: "centimetres", 3: "kilometres"}
#: How long to wait for the server's cookie before giving up.
CONNECT_WAIT_S = 3.0


@dataclass(frozen=True)
class Verdict:
    """Whether the setup looks right, and the one line that says so (or what to change)."""

    ok: bool
    text: str


def scale_verdict(distance_m: float, scale: float) -> Verdict:
    """Judge ``position_scale`` from the base-to-tip distance it gives (``distance_m``)."""
    lo, hi = PLAUSIBLE_M
    if lo <= distance_m <= hi:
        return Verdict(
            True,
            f"plausible: base-to-tip {distance_m:.3f} m is within {lo:g} to {hi:g} m "
            f"for this arm with position_scale {scale:g}",
        )
    measured = f"(base-to-tip is {distance_m:.4g} m with position_scale {scale:g})"
    for factor in _FACTORS:
        if lo <= distance_m * factor <= hi:
            suggested = scale * factor
            unit = _UNITS.get(round(math.log10(suggested)), f"units of {suggested:g} m")
            return Verdict(
                False, f"positions look like {unit}: set position_scale: {suggested:g} {measured}"
            )
    return Verdict(
        False,
        f"base-to-tip {distance_m:.4g} m is not plausible for this arm ({lo:g} to {hi:g} m) "
        "at any power-of-ten scale: are --base and --tip the arm's two bodies?",
    )


def up_axis_text(up_axis: str) -> str:
    """What ``up_axis`` does to the server's coordinates, in words."""
    if up_axis == "y":
        return "up axis y: the server's Y is world Z (world x, y, z = server x, -z, y)"
    return "up axis z: the server's axes are the world's"


@dataclass
class _Seen:
    """Arrival times of one body's reports (monotonic seconds)."""

    first_s: float
    last_s: float
    count: int = 1


@dataclass
class Collector:
    """Takes the client's reports (on its thread) into a ``BodyTracker``, with arrival times."""

    tracker: BodyTracker
    seen: dict[str, _Seen] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def on_report(self, report: TrackerReport, arrival_ns: int) -> None:
        """Count one report and update its body's pose."""
        now_s = arrival_ns * 1e-9
        with self.lock:
            seen = self.seen.get(report.sender)
            if seen is None:
                self.seen[report.sender] = _Seen(now_s, now_s)
            else:
                seen.last_s = now_s
                seen.count += 1
            self.tracker.update(
                report.sender, report.sensor, report.position, report.orientation_xyzw, now_s
            )

    def rate_hz(self, name: str, listened_s: float) -> float:
        """Reports per second of body ``name`` over the time it streamed."""
        seen = self.seen[name]
        span = seen.last_s - seen.first_s
        if seen.count < 2 or span <= 0:
            return seen.count / listened_s if listened_s > 0 else 0.0
        return (seen.count - 1) / span


def _xyz(values: np.ndarray) -> str:
    return " ".join(f"{v:9.4f}" for v in values)


def summarize(
    collector: Collector, listened_s: float, base: str, tip: str, out: TextIO
) -> Verdict:
    """Print the body table and the base-to-tip line; return the verdict (not printed)."""
    tracker = collector.tracker
    with collector.lock:
        names = sorted(collector.seen)
        width = max([len(n) for n in names] + [4])
        print(
            f"{'body':<{width}} {'reports':>8} {'rate Hz':>8}  {'x m':>9} {'y m':>9} {'z m':>9}",
            file=out,
        )
        for name in names:
            state = tracker.body(name)
            role = " (base)" if name == base else " (tip)" if name == tip else ""
            rate = collector.rate_hz(name, listened_s)
            if state.pose is not None:
                where = _xyz(state.pose.position)
            else:
                reasons = ", ".join(f"{r} x{c}" for r, c in sorted(state.dropped.items()))
                where = f"no valid pose ({reasons or 'other sensors only'})"
            print(f"{name:<{width}} {state.received:>8} {rate:>8.1f}  {where}{role}", file=out)
            if state.dropped and state.pose is not None:
                reasons = ", ".join(f"{r} x{c}" for r, c in sorted(state.dropped.items()))
                print(f"{'':<{width}} dropped: {reasons}", file=out)
        missing = [n for n in (base, tip) if tracker.body(n).pose is None]
        if missing:
            streamed = ", ".join(n for n in names if tracker.body(n).pose is not None) or "none"
            return Verdict(
                False,
                f"no valid pose of {', '.join(repr(n) for n in missing)} (bodies with poses: "
                f"{streamed}): give --base and --tip the XINGYING rigid body names, and set "
                "base_body and tip_body of mocap_node the same",
            )
        base_pose, tip_pose = tracker.body(base).pose, tracker.body(tip).pose
        assert base_pose is not None and tip_pose is not None
        relative = tip_in_base(base_pose, tip_pose).position
        distance = float(np.linalg.norm(relative))
        print(f"base-to-tip {base} -> {tip}: {distance:.4f} m", file=out)
        print(f"tip in the base frame: {_xyz(relative)} m", file=out)
    return scale_verdict(distance, tracker.frame.position_scale)


def check(
    host: str,
    port: int,
    seconds: float,
    *,
    frame: WorldFrame,
    base: str,
    tip: str,
    out: TextIO = sys.stdout,
) -> int:
    """Listen to ``host:port`` for ``seconds``, print what streams and a verdict line.

    Returns 0 when the named bodies stream at a plausible distance, 1 when the
    verdict asks for a change (or nothing streams).
    """
    collector = Collector(BodyTracker(frame, tip, base, stale_timeout_s=max(seconds, 1.0)))
    client = VrpnClient(
        host, port, on_report=collector.on_report, clock=time.monotonic_ns, backoff_max_s=0.5
    )
    target = f"{host}:{port}"
    try:
        client.start()
        deadline = time.monotonic() + CONNECT_WAIT_S
        while client.state is not ConnectionState.CONNECTED and time.monotonic() < deadline:
            time.sleep(0.02)
        if client.state is not ConnectionState.CONNECTED:
            reason = client.last_error or f"no answer in {CONNECT_WAIT_S:g} s"
            print(
                f"verdict: no VRPN server at {target} ({reason}): is XINGYING's VRPN output "
                "on (Data Casting) and are --host and --port its address?",
                file=out,
            )
            return 1
        began = time.monotonic()
        time.sleep(seconds)
        listened_s = time.monotonic() - began
    except KeyboardInterrupt:
        return 130
    finally:
        client.stop()
    print(f"VRPN server {target}: listened {listened_s:.1f} s", file=out)
    print(f"position_scale {frame.position_scale:g}, {up_axis_text(frame.up_axis)}", file=out)
    if not collector.seen:
        print(
            f"verdict: connected, but no tracker reports in {listened_s:.1f} s: in XINGYING, "
            "is VRPN enabled under Data Casting and are the rigid bodies tracked?",
            file=out,
        )
        return 1
    verdict = summarize(collector, listened_s, sender_name(base), sender_name(tip), out)
    print(f"verdict: {verdict.text}", file=out, flush=True)
    return 0 if verdict.ok else 1
