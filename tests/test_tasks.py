"""task_node through DDS: walks its steps, calls the effector, follows a body, stops safely."""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PointStamped

from harness import Probe, wait_until
from softarm_common.ros import STATE_QOS
from softarm_ik.control import runtime
from softarm_ik.control.trajectories import Workspace
from softarm_mocap.vrpn import VrpnServer
from softarm_msgs.msg import ValveState

NODES = Path(__file__).parent / "nodes"


def points(model_file: Path, uv: list[tuple[float, float]]) -> list[list[float]]:
    """Points on the model's workspace sheet, at planar coordinates in [-1, 1]."""
    workspace = Workspace.from_dict(runtime.load(model_file).workspace)
    return workspace.map_path(np.array(uv, dtype=float), fill=1.0).round(5).tolist()


def start_task(launch, tmp_path: Path, model_file: Path, task: dict, **params):
    task_file = tmp_path / "task.yaml"
    task_file.write_text(yaml.safe_dump(task))
    standin = launch.script(NODES / "task_standin.py", namespace="/softarm")
    standin.wait_for_log("stand-in ready")
    node = launch.node(
        "softarm_ik",
        "task_node",
        params={
            "task": str(task_file),
            "model": str(model_file),
            "report_dir": str(tmp_path / "reports"),
            "watch_valves": False,
            **params,
        },
        namespace="/softarm",
    )
    return standin, node


class Bridge:
    """A stand-in valve bridge's ``valve_state``: ``state`` every 50 ms, as the bridge at 20 Hz.

    Started before the task node, so the task's first valve_state is this one.
    """

    def __init__(self, probe: Probe, state: ValveState) -> None:
        self.state = state
        self._publisher = probe.publisher(ValveState, "/softarm/valve_state", STATE_QOS)
        self._done = threading.Event()
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self) -> None:
        while not self._done.wait(0.05):
            self._publisher.publish(self.state)

    def stop(self) -> None:
        self._done.set()


ENABLED = ValveState(enabled=True, status=ValveState.OK)


def calls(log: str) -> list[str]:
    return [line.split("call: ")[1].strip() for line in log.splitlines() if "call: " in line]


def test_walks_its_steps_and_calls_the_effector(launch, tmp_path: Path, model_file: Path):
    a, b = points(model_file, [(0.4, 0.0), (-0.4, 0.2)])
    task = {
        "name": "pick_place",
        "steps": [
            {"name": "pick", "target": a, "dwell": 2, "action": "grip"},
            {"name": "place", "target": b, "dwell": 2, "action": "release"},
            {"name": "rest", "target": a, "dwell": 1},
        ],
    }
    standin, node = start_task(launch, tmp_path, model_file, task)
    assert node.wait(30) == 0
    assert calls(standin.log()) == ["grip", "release"]  # in order, and no vent or stop
    report = next((tmp_path / "reports").glob("pick_place-*.md")).read_text()
    assert "task pick_place done; 3/3 steps completed" in report
    for row, name in enumerate(["pick", "place", "rest"], start=1):
        assert f"| {row} | {name} |" in report
    assert "| grip: ok (grip done) |" in report
    # The stand-in is a perfect arm: each step ends measured on its target.
    assert "error 0.0 mm" in node.log() and "max 0.0 mm" in report


def test_follows_a_moving_body_and_stops_when_it_is_lost(
    launch, probe: Probe, tmp_path: Path, model_file: Path
):
    start, end = np.array(points(model_file, [(-0.5, 0.0), (0.5, 0.0)]))
    max_step_m = 0.004
    targets = probe.subscribe(PointStamped, "/softarm/target", STATE_QOS)
    diagnostics = probe.subscribe(DiagnosticArray, "/diagnostics", 10)
    task = {
        "name": "handover",
        "on_stop": "keep",
        "steps": [{"name": "to_hand", "follow": "hand", "dwell": 1000, "action": "release"}],
    }
    # The hand's pose comes the real way: a VRPN server (the mocap's stand-in) to
    # mocap_node, which publishes every tracker on bodies/<name> in the world frame.
    server = VrpnServer(port=0).start()
    launch.node(
        "softarm_mocap",
        "mocap_node",
        params={
            "port": server.port,
            "tip_body": "arm_tip",
            "base_body": "",
            "publish_world_poses": True,
        },
        namespace="/softarm",
    )
    assert server.wait_for_clients(1, 30)
    moving, go = threading.Event(), threading.Event()
    moving.set()
    position = {"now": start}

    def publish_hand() -> None:
        t0 = None
        while moving.is_set():
            if go.is_set() and t0 is None:
                t0 = time.monotonic()
            share = 0.0 if t0 is None else min(1.0, (time.monotonic() - t0) / 3.0)
            position["now"] = start + share * (end - start)
            # The base is the fixed identity transform here: world = softarm_base.
            server.publish("hand", tuple(position["now"]), (0.0, 0.0, 0.0, 1.0))
            time.sleep(0.02)

    publisher = threading.Thread(target=publish_hand, daemon=True)
    publisher.start()
    standin, node = start_task(
        launch,
        tmp_path,
        model_file,
        task,
        base_body="",
        max_step_m=max_step_m,
        dead_band_m=0.001,
        body_timeout_s=0.3,
        body_wait_periods=5,
    )
    # The target locks on the hand, then follows it to its end point, in steps no
    # longer than max_step_m.
    targets.wait(lambda m: np.linalg.norm(_xyz(m.point) - start) < 0.002, timeout=30)
    targets.clear()
    go.set()
    targets.wait(lambda m: np.linalg.norm(_xyz(m.point) - end) < 0.002, timeout=30)
    moving.clear()
    publisher.join()
    got = np.array([_xyz(m.point) for m in targets.messages])
    assert np.linalg.norm(end - start) > 10 * max_step_m  # the limit had to act
    assert np.max(np.linalg.norm(np.diff(got, axis=0), axis=1)) <= max_step_m + 1e-6
    # The hand is gone: the target holds, a warning says why, then the task stops safely.
    node.wait_for_log("body hand lost: holding the target")
    diagnostics.wait(
        lambda m: any(
            s.name.endswith("task_node")
            and s.level == DiagnosticStatus.WARN
            and "lost" in s.message
            for s in m.status
        )
    )
    assert node.wait(30) == 1
    held = _xyz(targets.messages[-1].point)
    assert np.linalg.norm(held - end) < 0.002
    assert calls(standin.log()) == ["stop", "vent"]  # on_stop keep: no release; then vent
    assert "body hand lost for 6 periods" in node.log()
    server.stop()


def test_a_vent_during_a_task_releases_then_stops_with_the_reason(
    launch, probe: Probe, tmp_path: Path, model_file: Path
):
    a, b = points(model_file, [(0.4, 0.0), (-0.4, 0.2)])
    bridge = Bridge(probe, ENABLED)
    task = {
        "name": "carry",
        "on_stop": "release",
        "steps": [
            {"name": "pick", "target": a, "dwell": 1, "action": "grip"},
            {"name": "place", "target": b, "dwell": 1000, "action": "release"},
        ],
    }
    try:
        standin, node = start_task(launch, tmp_path, model_file, task, watch_valves=True)
        node.wait_for_log("valve_state: the valves are enabled")
        node.wait_for_log("step 2/2 place")  # gripped and carrying
        bridge.state = ValveState(
            enabled=False, status=ValveState.VENTED_WATCHDOG, detail="no command"
        )
        assert node.wait(20) == 1
    finally:
        bridge.stop()
    # The effector rule first (release), then the controller stops, then the vent.
    assert calls(standin.log()) == ["grip", "release", "stop", "vent"]
    reason = "valves vented (status"
    assert reason in node.log()
    report = next((tmp_path / "reports").glob("carry-*.md")).read_text()
    assert reason in report and "1/2 steps completed" in report


def test_vented_valves_hold_the_task_until_they_are_enabled(
    launch, probe: Probe, tmp_path: Path, model_file: Path
):
    (a,) = points(model_file, [(0.4, 0.0)])
    # Vented, as a real arm's bridge is from its start until a person enables it.
    bridge = Bridge(
        probe, ValveState(enabled=False, status=ValveState.VENTED_COMMAND, detail="call enable")
    )
    # 30 periods of the stand-in's 0.1 s: 3 s if they counted while vented.
    task = {"name": "reach", "steps": [{"name": "reach", "target": a, "dwell": 30}]}
    try:
        standin, node = start_task(launch, tmp_path, model_file, task, watch_valves=True)
        said = (
            "waiting for the valves before the task goes on: valves vented (status 2: call enable)"
        )
        wait_until(lambda: said in node.log(), timeout=20, what="the hold said")
        time.sleep(4.0)  # periods arrive all along: none may count
        assert node.alive() and "task reach done" not in node.log()
        bridge.state = ENABLED
        assert node.wait(30) == 0
    finally:
        bridge.stop()
    assert "task reach done" in node.log()
    assert calls(standin.log()) == []  # no stop, no vent
    report = next((tmp_path / "reports").glob("reach-*.md")).read_text()
    assert "waiting for the valves before the task goes on" in report


def test_ctrl_c_releases_the_grip_stops_the_controller_then_vents(
    launch, tmp_path: Path, model_file: Path
):
    (a,) = points(model_file, [(0.0, 0.0)])
    task = {
        "name": "hold",
        "on_stop": "release",
        "steps": [
            {"name": "pick", "target": a, "dwell": 1, "action": "grip"},
            {"name": "wait", "target": a, "dwell": 1000},
        ],
    }
    standin, node = start_task(launch, tmp_path, model_file, task)
    wait_until(lambda: "grip" in calls(standin.log()), timeout=30)
    node.wait_for_log("step 2/2")
    node.send(signal.SIGINT)
    assert node.wait(30) == 130  # interrupted: not a task that finished
    assert calls(standin.log()) == ["grip", "release", "stop", "vent"]
    report = next((tmp_path / "reports").glob("hold-*.md")).read_text()
    assert "stopped at step 2: stopped on request (SIGINT or SIGTERM)" in report
    assert "The effector was released" in report


def _xyz(point) -> np.ndarray:
    return np.array([point.x, point.y, point.z])
