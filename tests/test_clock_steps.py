"""A step of the system clock under a running node: ik_controller moves its schedule, the
collector stops.

The system clock cannot be stepped in a test, but a node judges a step against the steady
clock (``softarm_common.periodic.ClockWatch``): a step of the wall clock by +D looks to
it exactly like the steady clock jumping back by D. So each node runs in this process
(its own executor, on a background thread) with its watch swapped for one whose steady
clock is ``time.monotonic_ns() - offset``, and the test changes ``offset`` right after a
command it received. Cadence is measured on that same stepped steady clock: it is the
time that kept running while the wall clock stepped.
"""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Log
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from harness import Probe, wait_until
from softarm_common.cli import EXIT_ERROR
from softarm_common.launching import write_params_file
from softarm_common.periodic import ClockWatch
from softarm_common.ros import COMMAND_QOS, STATE_QOS, from_stamp
from softarm_common.ros.run import make_executor
from softarm_msgs.msg import ControllerState, PressureCommand

S = 1_000_000_000
#: How late a command may arrive on a loaded machine (a tick, DDS, a stalled executor); a
#: schedule that was not moved is off by the whole step (1.1 s and more here).
ARRIVAL_JITTER_S = 0.3
_REPORT_QOS = QoSProfile(
    depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


class SteppedSteady:
    """A steady clock for a ``ClockWatch``: the monotonic clock minus an offset."""

    def __init__(self) -> None:
        self.offset_ns = 0

    def __call__(self) -> int:
        return time.monotonic_ns() - self.offset_ns

    def step_wall(self, seconds: float) -> None:
        """Make it look as if the wall clock stepped by ``seconds``."""
        self.offset_ns += round(seconds * S)


class Timeline:
    """Messages of one topic, each with the stepped steady clock's reading at arrival.

    ``on_message(msg)`` runs in the probe's thread right after a message is kept: the
    clock is stepped there, so every reading is on one side of the step or the other.
    """

    def __init__(
        self,
        probe: Probe,
        msg_type: type,
        topic: str,
        *,
        qos: Any,
        steady: SteppedSteady,
        on_message: Callable[[Any], None],
    ) -> None:
        self.steady = steady
        self.arrivals: list[tuple[int, Any]] = []
        self._on_message = on_message
        self._probe = probe
        self._sub = probe.node.create_subscription(msg_type, topic, self._push, qos)

    def _push(self, msg: Any) -> None:
        self.arrivals.append((self.steady(), msg))
        self._on_message(msg)

    def close(self) -> None:
        self._probe.node.destroy_subscription(self._sub)


class Watchers:
    """The probe, with everything logged on /rosout and said on /diagnostics in this module."""

    def __init__(self, probe: Probe) -> None:
        self.probe = probe
        self.logs = probe.subscribe(Log, "/rosout", 1000)
        self.diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics", 100)

    def lines(self, logger: str, level: int) -> list[str]:
        """What ``logger`` logged at ``level`` so far."""
        return [m.msg for m in list(self.logs.messages) if m.name == logger and m.level == level]

    def wait_line(self, logger: str, level: int, pattern: str, timeout: float) -> str:
        """The first line of ``logger`` at ``level`` that matches ``pattern``."""
        return self.logs.wait(
            lambda m: m.name == logger and m.level == level and re.search(pattern, m.msg),
            timeout,
        ).msg

    def statuses(self, name: str) -> list[DiagnosticStatus]:
        """The statuses named ``name`` so far."""
        return [s for a in list(self.diagnostics.messages) for s in a.status if s.name == name]


@pytest.fixture(scope="module")
def watchers(probe: Probe) -> Watchers:
    return Watchers(probe)


class Spinning:
    """A node spinning in this process under its own executor, on a background thread."""

    def __init__(self, node: Any, executor: str) -> None:
        self.node = node
        self._executor = make_executor(executor)
        self._executor.add_node(node)
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and rclpy.ok():
                self._executor.spin_once(timeout_sec=0.05)
        except BaseException as error:
            self.error = error

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        assert not self._thread.is_alive(), "the node's executor did not stop"
        self.node.close()
        self._executor.remove_node(self.node)
        self.node.destroy_node()
        self._executor.shutdown()
        if self.error is not None:
            raise self.error


@contextmanager
def in_process(
    make: Callable[[], Any],
    params_file: Path,
    namespace: str,
    *,
    watch: str,
    steady: SteppedSteady,
    executor: str = "events",
) -> Iterator[Any]:
    """Build a node from ``params_file`` in ``namespace``, watch its clock on ``steady``, spin it.

    Like ``run_node``: ``start()`` before spinning, ``close()`` after, under the node's
    own executor. Its ``ClockWatch`` (attribute ``watch``) is replaced before its first
    look at the clock.
    """
    ros_args = ["-r", f"__ns:={namespace}", "--params-file", str(params_file)]
    rclpy.init(args=["clock_steps", "--ros-args", *ros_args])
    spinning = None
    try:
        node = make()
        assert isinstance(getattr(node, watch), ClockWatch)  # system time: watched
        setattr(node, watch, ClockWatch(steady_ns=steady))
        node.start()
        spinning = Spinning(node, executor)
        yield node
    finally:
        if spinning is not None:
            spinning.stop()
        rclpy.try_shutdown()


# ----- ik_controller


def run_controller_through_a_step(
    watchers: Watchers,
    tmp_path: Path,
    model_file: Path,
    namespace: str,
    *,
    period_s: float,
    n_steps: int,
    step_after: int,
    step_s: float,
) -> dict[str, Any]:
    """Run a trajectory; right after step ``step_after`` arrives, the wall clock steps."""
    steady = SteppedSteady()
    seen: dict[str, Any] = {}

    def make() -> Any:
        from softarm_ik.ik_controller_node import IkController

        seen["node"] = IkController()
        return seen["node"]

    def on_state(state: ControllerState) -> None:
        if state.step == step_after and "first_ns" not in seen:
            seen["first_ns"] = seen["node"].loop.schedule.first_ns
            steady.step_wall(step_s)

    probe = watchers.probe
    states = Timeline(
        probe,
        ControllerState,
        f"{namespace}/controller_state",
        qos=STATE_QOS,
        steady=steady,
        on_message=on_state,
    )
    # The "valves": the controller's first command waits for a subscriber.
    commands = probe.subscribe(PressureCommand, f"{namespace}/pressure_command", COMMAND_QOS)
    logger = f"{namespace.strip('/')}.ik_controller"
    params = {
        "model": str(model_file),
        "trajectory": "circle",
        "n_steps": n_steps,
        "lead_in_steps": 0,
        "period_s": period_s,
        "base_body": "",
    }
    params_file = write_params_file(tmp_path / "ik_controller.yaml", params)
    try:
        with in_process(
            make, params_file, namespace, watch="clock_watch", steady=steady
        ) as controller:
            watchers.wait_line(logger, Log.INFO, rf"trajectory circle done: {n_steps} steps", 20)
            seen["counts"] = dict(controller.loop.counts)
            seen["steps_watched"] = controller.clock_watch.steps
            seen["shifted_ns"] = controller.loop.schedule.first_ns - seen["first_ns"]
            seen["finished"] = controller.finished
        seen["arrivals"] = list(states.arrivals)
        seen["commands"] = len(commands.messages)
        seen["warnings"] = watchers.lines(logger, Log.WARN)
        seen["statuses"] = watchers.statuses(f"{namespace}/ik_controller")
    finally:
        states.close()
    return seen


def check_controller_run(
    seen: dict[str, Any], *, period_s: float, n_steps: int, step_after: int, step_s: float
) -> None:
    arrivals = seen["arrivals"]
    steps = [s.step for _t, s in arrivals]
    # Every step once, in order, and no more commands than steps.
    assert steps == list(range(n_steps)), steps
    assert seen["commands"] == n_steps
    assert seen["finished"]
    # One command per period of the steady clock across the step: no catch-up burst,
    # no gap (measured at arrival here; the node sends within its 50-ms tick).
    steady_s = np.array([t for t, _s in arrivals]) / S
    gaps = np.diff(steady_s)
    assert np.all(np.abs(gaps - period_s) < ARRIVAL_JITTER_S), gaps.round(3).tolist()
    assert abs((steady_s[-1] - steady_s[0]) - (n_steps - 1) * period_s) < ARRIVAL_JITTER_S
    # The stamps are on the stepped wall clock: across the step they moved by it too.
    stamps_s = np.array([from_stamp(s.header.stamp) for _t, s in arrivals]) / S
    across = stamps_s[step_after + 1] - stamps_s[step_after]
    assert abs(across - (period_s + step_s)) < ARRIVAL_JITTER_S, across
    # One step seen and counted, the schedule moved by it.
    assert seen["steps_watched"] == 1
    assert seen["counts"]["clock_steps"] == 1
    assert abs(seen["shifted_ns"] - step_s * S) < 0.05 * S, seen["shifted_ns"]
    stepped = [w for w in seen["warnings"] if "the system clock stepped" in w]
    assert len(stepped) == 1, seen["warnings"]
    said = re.fullmatch(
        r"the system clock stepped ([+-]\d+\.\d{3}) s \(1 so far\): the schedule moved with "
        r"it, so no step is sent early, late or twice",
        stepped[0],
    )
    assert said is not None, stepped[0]
    assert abs(float(said[1]) - step_s) < 0.05
    # /diagnostics: each step's status counts the steps of the clock so far.
    by_step = {
        int(values["step"]): values["clock_steps"]
        for values in ({kv.key: kv.value for kv in s.values} for s in seen["statuses"])
    }
    assert sorted(by_step) == list(range(n_steps))
    assert all(by_step[k] == ("0" if k <= step_after else "1") for k in by_step), by_step


def test_after_a_step_forward_the_controller_sends_no_burst(
    watchers, tmp_path, model_file
) -> None:
    # +1.5 s: on an unshifted schedule the next 3 steps would all be due at once.
    shape = {"period_s": 0.4, "n_steps": 7, "step_after": 2, "step_s": 1.5}
    seen = run_controller_through_a_step(watchers, tmp_path, model_file, "/clock_fwd", **shape)
    check_controller_run(seen, **shape)


def test_after_a_step_back_the_controller_leaves_no_gap(watchers, tmp_path, model_file) -> None:
    # -0.7 s (more than ClockWatch's 0.5 s): an unshifted schedule would fall silent
    # for 0.7 s more than the period. Less than a period, and right after a command, so
    # the steady clock's jump forward (how the step is made here) skips no due time.
    shape = {"period_s": 1.2, "n_steps": 6, "step_after": 2, "step_s": -0.7}
    seen = run_controller_through_a_step(watchers, tmp_path, model_file, "/clock_back", **shape)
    check_controller_run(seen, **shape)


# ----- collector


def _collector() -> Any:
    from softarm_ik.collector_node import Collector

    return Collector()


@pytest.mark.parametrize(("step_s", "tag"), [(30.0, "fwd"), (-2.0, "back")])
def test_a_step_of_the_clock_stops_the_collector(watchers, tmp_path, step_s, tag) -> None:
    namespace = f"/collect_{tag}"
    period_s, before = 0.2, 3
    steady = SteppedSteady()

    def on_command(_msg: PressureCommand) -> None:
        if len(commands.arrivals) == before:
            steady.step_wall(step_s)

    commands = Timeline(
        watchers.probe,
        PressureCommand,
        f"{namespace}/pressure_command",
        qos=COMMAND_QOS,
        steady=steady,
        on_message=on_command,
    )
    reports = watchers.probe.subscribe(String, f"{namespace}/campaign_report", _REPORT_QOS)
    logger = f"{namespace.strip('/')}.collector"
    name = f"{namespace}/collector"
    params = {
        "period_s": period_s,
        "n_frames": 1000,
        "seed": 3,
        "mode": "independent",
        "recorder": "",
        "watch_valves": False,
        "watch_pose": False,
    }
    stepped = re.escape(f"{step_s:+.3f}")
    reason = (
        rf"the system clock stepped {stepped} s at arm time \d+\.\d{{3}} s: the stamps in "
        r"the bag no longer follow one time line, so no frame around the step can be "
        r"judged; resume into a new bag \(and let NTP slew, not step, during a campaign\)"
    )
    params_file = write_params_file(tmp_path / "collector.yaml", params)
    try:
        with in_process(
            _collector, params_file, namespace, watch="_clock_watch", steady=steady
        ) as collector:
            line = watchers.wait_line(logger, Log.ERROR, "^campaign stopped: ", 20)
            assert re.fullmatch(
                rf"campaign stopped: {reason}; resume with start_frame:={before} "
                r"redo_frames:=\[[\d, ]*\]",
                line,
            ), line
            # Set once the report is out (what run_node exits with).
            wait_until(lambda: collector.exit_code == EXIT_ERROR, 5, "exit code 2")
            assert collector.finished
            assert re.fullmatch(reason, collector.campaign.stopped), collector.campaign.stopped
            report = json.loads(
                reports.wait(lambda m: json.loads(m.data)["outcome"] != "running", 10).data
            )
            assert report["outcome"] == "stopped"
            assert re.fullmatch(reason, report["stopped_reason"]), report["stopped_reason"]
            assert report["resume"].startswith(f"start_frame:={before} redo_frames:=")

            # Its diagnostics say why it stopped: at once (under run_node the loop ends
            # with the stop), then, still spinning here, once a second; three means at
            # least a second (five slots) passed since the stop.
            def stopped() -> list[DiagnosticStatus]:
                return [s for s in watchers.statuses(name) if s.message.startswith("stopped")]

            wait_until(lambda: len(stopped()) >= 3, 10, "three stopped statuses")
            said = stopped()[0]
            assert said.level == DiagnosticStatus.ERROR
            assert re.fullmatch(f"stopped: {reason}", said.message), said.message
            # No frame after the stop: the three before the step are all that went out.
            assert len(commands.arrivals) == before
            assert "campaign report: stopped; " in " ".join(watchers.lines(logger, Log.INFO))
    finally:
        commands.close()
