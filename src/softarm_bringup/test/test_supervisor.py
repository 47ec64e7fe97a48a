"""The supervisor's ordering and failure handling, with throwaway executables."""

from __future__ import annotations

import json
import os
import stat
import sys
import textwrap
import threading
from pathlib import Path

import pytest
import yaml

from softarm_bringup.bringup import parse_overrides
from softarm_bringup.supervisor import (
    NodeFailedError,
    NodeSpec,
    Supervisor,
    config_path,
    load_config,
)
from softarm_common.arm import ArmDescription
from softarm_common.errors import ConfigError, SoftarmError
from softarm_common.launching import find_executable
from softarm_sim import SimulatorConfig

# A "node" that notes its start and its SIGINT in a shared file, then behaves as told
# ("long": a run with an end of its own, which a signal interrupts: exit 130;
# "badstop": exits 2 when stopped; "chatty": 20,000 lines before it is ready).
NODE = textwrap.dedent(
    """\
    #!{python}
    import signal, sys, time
    name, journal, behaviour = sys.argv[1], sys.argv[2], sys.argv[3]
    def note(what):
        with open(journal, "a") as f:
            f.write(f"{{name}} {{what}}\\n")
    def on_int(*_):
        note("stopped"); sys.exit({{"long": 130, "badstop": 2}}.get(behaviour, 0))
    signal.signal(signal.SIGINT, on_int)
    signal.signal(signal.SIGTERM, on_int)
    note("started")
    if behaviour == "chatty":
        for i in range(20000):
            print(f"line {{i}}")
    print(f"{{name}} running", flush=True)
    if behaviour == "finish":
        time.sleep(0.3); note("finished"); sys.exit(0)
    if behaviour == "crash":
        time.sleep(0.3); sys.exit(3)
    while True:
        time.sleep(0.05)
    """
)


@pytest.fixture
def prefix(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    lib = tmp_path / "prefix/lib/fakepkg"
    lib.mkdir(parents=True)
    exe = lib / "node"
    exe.write_text(NODE.format(python=sys.executable))
    exe.chmod(exe.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{tmp_path / 'prefix'}{os.pathsep}/nonexistent")
    return tmp_path


def spec(name: str, journal: Path, behaviour: str = "run", **kwargs) -> NodeSpec:
    kwargs.setdefault("ready", f"{name} running")
    return NodeSpec(
        "fakepkg", "node", name=name, arguments=[name, str(journal), behaviour], **kwargs
    )


def events(journal: Path) -> list[str]:
    return journal.read_text().splitlines()


def test_a_finished_node_ends_the_run_and_the_rest_stop_newest_first(prefix: Path) -> None:
    journal = prefix / "journal"
    supervisor = Supervisor(
        [
            spec("recorder", journal),
            spec("bridge", journal),
            spec("collector", journal, "finish", ends_run=True),
        ],
        prefix / "logs",
        echo=None,
    )
    assert supervisor.run(timeout_s=30) == 0
    log = events(journal)
    assert log[:3] == ["recorder started", "bridge started", "collector started"]
    assert log[3:] == ["collector finished", "bridge stopped", "recorder stopped"]
    assert supervisor.exit_codes == {"collector": 0, "bridge": 0, "recorder": 0}
    assert "bridge running" in (prefix / "logs/bridge.log").read_text()
    params = prefix / "logs/bridge.params.yaml"
    assert not params.exists()  # no parameters, no file


def test_a_signal_before_the_run_ends_returns_130_only_if_the_run_had_an_end(
    prefix: Path,
) -> None:
    journal = prefix / "journal"
    for ends_run, expected in ((True, 130), (False, 0)):
        supervisor = Supervisor(
            [spec("recorder", journal), spec("collector", journal, "long", ends_run=ends_run)],
            prefix / f"logs-{ends_run}",
            echo=None,
        )
        supervisor.start()
        threading.Timer(0.3, supervisor.request_stop).start()  # as Ctrl-C does
        assert supervisor.run() == expected
        assert supervisor.exit_codes == {"collector": 130, "recorder": 0}


def test_a_failed_required_node_stops_the_set_and_says_which(prefix: Path) -> None:
    journal = prefix / "journal"
    supervisor = Supervisor(
        [spec("recorder", journal), spec("bridge", journal, "crash")],
        prefix / "logs",
        echo=None,
    )
    with pytest.raises(NodeFailedError, match=r"bridge exited with code 3; its log: .*bridge"):
        supervisor.run(timeout_s=30)
    assert events(journal)[-1] == "recorder stopped"


def test_a_node_that_never_gets_ready_fails_the_start(prefix: Path) -> None:
    journal = prefix / "journal"
    slow = spec("bridge", journal)
    slow.ready, slow.ready_timeout_s = "never printed", 0.5
    supervisor = Supervisor([spec("recorder", journal), slow], prefix / "logs", echo=None)
    with pytest.raises(NodeFailedError, match="bridge did not log 'never printed'"):
        supervisor.run(timeout_s=30)
    assert events(journal)[-2:] == ["bridge stopped", "recorder stopped"]


def test_an_optional_node_may_fail_and_that_is_said(prefix: Path, capsys) -> None:
    journal = prefix / "journal"
    supervisor = Supervisor(
        [
            spec("viewer", journal, "crash", required=False),
            spec("collector", journal, "long", ends_run=True),
        ],
        prefix / "logs",
        echo=None,
    )
    threading.Timer(1.5, supervisor.request_stop).start()
    assert supervisor.run(timeout_s=30) == 130
    assert supervisor.exit_codes["viewer"] == 3
    said = capsys.readouterr().err
    assert said.count("bringup: viewer exited with code 3 (not required: the set goes on)") == 1


def test_a_required_node_that_ends_while_the_set_runs_fails_it(prefix: Path) -> None:
    journal = prefix / "journal"
    supervisor = Supervisor(
        [spec("bridge", journal, "finish"), spec("collector", journal, "long", ends_run=True)],
        prefix / "logs",
        echo=None,
    )
    with pytest.raises(NodeFailedError, match=r"bridge exited with code 0 while the set ran"):
        supervisor.run(timeout_s=30)
    assert events(journal)[-1] == "collector stopped"


def test_a_node_that_does_not_stop_cleanly_fails_a_finished_run(prefix: Path) -> None:
    journal = prefix / "journal"
    supervisor = Supervisor(
        [
            spec("recorder", journal, "badstop"),
            spec("collector", journal, "finish", ends_run=True),
        ],
        prefix / "logs",
        echo=None,
    )
    with pytest.raises(
        NodeFailedError, match=r"recorder did not stop cleanly \(exited with code 2\)"
    ):
        supervisor.run(timeout_s=30)
    assert supervisor.exit_codes == {"collector": 0, "recorder": 2}


def test_a_signal_while_the_set_starts_stops_it_in_order_and_is_an_interruption(
    prefix: Path,
) -> None:
    journal = prefix / "journal"
    slow = spec("bridge", journal)
    slow.ready = "never printed"
    supervisor = Supervisor(
        [spec("recorder", journal), slow, spec("collector", journal, "long", ends_run=True)],
        prefix / "logs",
        echo=None,
    )
    threading.Timer(0.5, supervisor.request_stop).start()  # as Ctrl-C does
    assert supervisor.run(timeout_s=30) == 130  # the collector never started
    assert events(journal)[-2:] == ["bridge stopped", "recorder stopped"]


@pytest.mark.parametrize("console", ["broken", "stalled"])
def test_a_console_that_breaks_or_stalls_loses_no_line_of_a_node(prefix: Path, console) -> None:
    journal = prefix / "journal"
    stalled = threading.Event()

    def echo(line: str) -> None:
        if console == "broken":
            raise BrokenPipeError(32, "Broken pipe")
        stalled.wait(60)  # XOFF: the terminal takes nothing

    supervisor = Supervisor(
        [spec("chatty", journal, "chatty"), spec("collector", journal, "finish", ends_run=True)],
        prefix / "logs",
        echo=echo,
    )
    try:
        assert supervisor.run(timeout_s=30) == 0
    finally:
        stalled.set()
    lines = (prefix / "logs/chatty.log").read_text().splitlines()
    assert lines[:20000] == [f"line {i}" for i in range(20000)]
    assert "chatty running" in lines


def test_a_healthy_console_gets_every_line_before_the_run_returns(prefix: Path) -> None:
    journal = prefix / "journal"
    shown: list[str] = []
    supervisor = Supervisor(
        [spec("chatty", journal, "chatty"), spec("collector", journal, "finish", ends_run=True)],
        prefix / "logs",
        echo=shown.append,
    )
    assert supervisor.run(timeout_s=30) == 0
    assert shown.count("[chatty] chatty running") == 1
    assert [line for line in shown if line.startswith("[chatty] line ")] == [
        f"[chatty] line {i}" for i in range(20000)
    ]


def test_config_files_merge_shared_parameters_and_overrides(tmp_path: Path) -> None:
    config = tmp_path / "set.yaml"
    config.write_text(
        textwrap.dedent("""\
        namespace: /arm2
        parameters: {use_sim_time: true}
        nodes:
          - {package: softarm_sim, executable: fake_hardware,
             parameters: {seed: 3}}
          - {package: softarm_ik, executable: collector, ends_run: true,
             parameters: {n_frames: 100}}
        """)
    )
    specs = load_config(config, parse_overrides(["collector.n_frames=7", "collector.mode=x"]))
    assert [s.label for s in specs] == ["fake_hardware", "collector"]
    # The set's arm (none named: the packaged simulated arm, as fake_hardware plays it).
    assert specs[0].parameters.pop("arm") == ""
    assert json.loads(specs[1].parameters.pop("arm")) == SimulatorConfig.default().record(3)
    assert specs[0].parameters == {"use_sim_time": True, "seed": 3}
    assert specs[1].parameters == {"use_sim_time": True, "n_frames": 7, "mode": "x"}
    assert specs[1].ends_run and specs[0].namespace == "/arm2"


def test_bad_configurations_are_clear_errors(tmp_path: Path, prefix: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("nodes:\n  - {package: p, executable: e, colour: red}\n")
    with pytest.raises(ConfigError, match="unknown node keys"):
        load_config(bad)
    with pytest.raises(ConfigError, match="no executable 'nope' of package 'fakepkg'"):
        find_executable("fakepkg", "nope")
    with pytest.raises(SoftarmError, match=r"node\.parameter=value"):
        parse_overrides(["seed=3"])


CONFIGS = sorted((Path(__file__).parents[1] / "config").glob("*.yaml"))


@pytest.mark.parametrize("config", CONFIGS, ids=[c.name for c in CONFIGS])
def test_every_shipped_configuration_names_installed_nodes(config: Path) -> None:
    # A real arm's set names the user's description, which they write first.
    specs = load_config(config, arm="arm" if config.name.startswith("real_arm") else None)
    assert specs, config
    for node in specs:
        assert find_executable(node.package, node.executable).name == node.executable
    # Stop order is the reverse of start order: the recorder must start first.
    assert specs[0].executable == "recorder"
    assert sum(s.ends_run for s in specs) == 1


def test_nodes_stop_when_the_supervisor_is_killed(prefix: Path) -> None:
    import signal as sig
    import subprocess
    import time

    journal = prefix / "journal"
    script = prefix / "supervise.py"
    script.write_text(
        textwrap.dedent(f"""\
        from softarm_bringup.supervisor import NodeSpec, Supervisor
        spec = NodeSpec("fakepkg", "node", name="bridge", ready="bridge running",
                        arguments=["bridge", {str(journal)!r}, "run"])
        Supervisor([spec], {str(prefix / "logs")!r}, echo=None).run()
        """)
    )
    supervisor = subprocess.Popen([sys.executable, str(script)], env=os.environ.copy())
    deadline = time.monotonic() + 20
    while not (journal.exists() and "bridge started" in journal.read_text()):
        assert time.monotonic() < deadline, "the node never started"
        time.sleep(0.05)
    supervisor.send_signal(sig.SIGKILL)
    supervisor.wait(5)
    while "bridge stopped" not in journal.read_text():
        assert time.monotonic() < deadline + 10, "the node outlived its supervisor"
        time.sleep(0.05)


def test_a_shipped_node_set_is_found_by_name_with_or_without_yaml() -> None:
    by_name = load_config("sim_campaign")
    by_file = load_config("sim_campaign.yaml")
    assert [s.label for s in by_name] == [s.label for s in by_file]
    assert {"collector", "recorder"} <= {s.label for s in by_name}


def test_an_unknown_node_set_names_the_shipped_ones(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"no_such_set does not exist.*real_arm_campaign"):
        load_config("no_such_set")
    with pytest.raises(ConfigError, match="is a directory"):
        load_config(tmp_path)


@pytest.mark.parametrize("name", ["real_arm_campaign", "real_arm_tracking"])
def test_real_arm_node_sets_record_their_topics_only(name: str) -> None:
    """A ten-hour bag must not fill with /rosout, /parameter_events and /diagnostics."""
    specs = load_config(name, arm="arm")
    (recorder,) = [spec for spec in specs if spec.executable == "recorder"]
    topics = recorder.parameters["topics"]
    assert {"pressure_command", "valve_state", "tip_pose"} <= set(topics)
    assert not any(topic.startswith("/") for topic in topics), topics


def test_set_for_a_node_the_set_does_not_start_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"'valve_brigde' \(did you mean 'valve_bridge'\?\)"):
        load_config("real_arm_campaign", {"valve_brigde": {"max_pressure_kpa": 100.0}})


def _arm_file(path: Path, **changes: object) -> Path:
    path.write_text(yaml.safe_dump(ArmDescription.default().replace(**changes).to_dict()))
    return path


@pytest.mark.parametrize("name", ["real_arm_campaign", "real_arm_tracking"])
def test_a_real_arm_set_starts_only_once_its_arm_is_written(name: str, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"arm 'my_arm\.yaml': no such file"):
        load_config(name)
    # Copied beside the arm's description, as docs/real-arm.md says: the arm is found there.
    copy = tmp_path / f"{name}.yaml"
    copy.write_text(config_path(name).read_text())
    arm = ArmDescription.default().replace(name="bench", segment_lengths_m=(0.14, 0.1))
    (tmp_path / "my_arm.yaml").write_text(yaml.safe_dump(arm.to_dict()))
    specs = load_config(copy)
    takes_arm = {s.label: s.parameters.get("arm") for s in specs}
    assert "arm" not in specs[1].parameters and "arm" not in specs[2].parameters  # bridge, mocap
    for label in ("recorder", "collector" if "campaign" in name else "ik_controller"):
        assert json.loads(takes_arm[label]) == arm.record(), label


def test_the_arm_is_named_once_and_checked_against_the_set(tmp_path: Path) -> None:
    config = tmp_path / "set.yaml"
    config.write_text(
        textwrap.dedent("""\
        arm: sim_arm
        nodes:
          - {package: softarm_bag, executable: recorder}
          - {package: softarm_sim, executable: fake_hardware, parameters: {seed: 4}}
          - {package: softarm_ik, executable: ik_controller, parameters: {model: m.npz}}
        """)
    )
    specs = load_config(config)
    record = SimulatorConfig.default().record(4)
    assert specs[1].parameters["arm"] == str(config_path_of_sim())
    for spec in (specs[0], specs[2]):
        assert json.loads(spec.parameters["arm"]) == record
    # --set a node's own arm: refused, the arm is the set's.
    with pytest.raises(ConfigError, match="ik_controller names an arm of its own"):
        load_config(config, {"ik_controller": {"arm": "other.yaml"}})
    # A simulator file for a set without a simulator.
    real = tmp_path / "real.yaml"
    real.write_text("arm: sim_arm\nnodes:\n  - {package: softarm_bag, executable: recorder}\n")
    with pytest.raises(ConfigError, match="is a simulator file, but this node set runs no"):
        load_config(real)
    # Wiring valve_bridge cannot drive.
    wired = _arm_file(tmp_path / "wired.yaml", board_channels=(1, 0, 2, 3, 4, 5))
    bridge = tmp_path / "bridge.yaml"
    bridge.write_text("nodes:\n  - {package: softarm_driver, executable: valve_bridge}\n")
    with pytest.raises(
        ConfigError, match=r"board_channels \[1, 0, 2, 3, 4, 5\], but valve_bridge"
    ):
        load_config(bridge, arm=str(wired))
    with pytest.raises(ConfigError, match=r"top-level keys .*'arms'"):
        real.write_text("arms: x\nnodes: []\n")
        load_config(real)


def config_path_of_sim() -> Path:
    from softarm_sim.config import default_simulator_path

    return default_simulator_path()
