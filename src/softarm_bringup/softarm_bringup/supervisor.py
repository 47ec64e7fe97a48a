"""Starting a set of nodes as processes, watching them, and stopping them in a safe order.

What ``ros2 launch`` does for a Jazzy install, for here, where the launch system is not
on PyPI, and with the one ordering the arm needs: nodes stop in the reverse of their
start order, so command sources (collector, controller) stop first, the valve bridge
then vents, and the recorder, started first, stops last and so records the vent.
Each child runs in its own session: a Ctrl-C in the terminal reaches the supervisor
only, which then stops the children one by one (so does SIGTERM, and SIGHUP when the
terminal or SSH session goes). Every line a node prints goes to its log file; the
console echo is best effort, so a console that stalls or breaks (XOFF, a stalled SSH
session, a closed pipe) drops echo lines, never a node's output.
"""

from __future__ import annotations

import contextlib
import ctypes
import difflib
import json
import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml
from ament_index_python.packages import get_package_share_directory

from softarm_common.arm import (
    arm_label,
    description_of,
    load_arm,
    read_yaml_mapping,
    share_config_path,
)
from softarm_common.cli import EXIT_INTERRUPTED
from softarm_common.errors import ConfigError, SoftarmError
from softarm_common.launching import find_executable, node_command, write_params_file
from softarm_common.yamlfile import load_yaml
from softarm_sim.config import SimulatorConfig

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    """In the child, before exec: get SIGTERM when the supervisor dies, even by SIGKILL.

    Then a crashed or killed bringup still leaves no node running: the valve bridge
    vents on that SIGTERM as on any other.
    """
    ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


class NodeFailedError(SoftarmError):
    """A required node failed: it exited on its own, or did not stop cleanly."""


class _InterruptedError(Exception):
    """A signal asked the set to stop while it was starting."""


#: Exit codes of a node that stopped as asked: done, or interrupted before its end.
CLEAN_STOP_CODES = (0, EXIT_INTERRUPTED)


@dataclass
class NodeSpec:
    """One node to start: what ``ros2 run`` would run, with its ROS arguments.

    ``required``: it must run until the set stops, and stop cleanly: any exit before
    (unless ``ends_run`` and 0), or an unclean stop, fails the run. ``ends_run``: its
    clean exit ends the run (a collector that finished its campaign, a controller that
    finished its path); such a node is always required.
    ``ready``: a text the node logs once it is ready; the next node starts only then
    (a recorder must be subscribed before the collector publishes its first frame).
    """

    package: str
    executable: str
    name: str | None = None
    namespace: str = "/softarm"
    parameters: dict[str, Any] = field(default_factory=dict)
    remappings: dict[str, str] = field(default_factory=dict)
    arguments: list[str] = field(default_factory=list)
    required: bool = True
    ends_run: bool = False
    ready: str | None = None
    ready_timeout_s: float = 30.0

    @property
    def label(self) -> str:
        """The name shown in logs."""
        return self.name or self.executable

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], namespace: str = "/softarm") -> NodeSpec:
        """Build a spec from one entry of a bringup YAML file."""
        if not isinstance(data, Mapping):
            raise ConfigError(
                f"a node entry is {_shown(data)}, not a mapping with package and executable"
            )
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise ConfigError(
                f"unknown node keys {sorted(map(str, unknown))}; known: {sorted(known)}"
            )
        if "package" not in data or "executable" not in data:
            raise ConfigError(f"a node needs 'package' and 'executable': {_shown(dict(data))}")
        values = {"namespace": namespace, **data}
        label = str(values.get("name") or values["executable"])
        for key in ("parameters", "remappings"):
            if values.get(key) is None:
                values[key] = {}  # `parameters:` left empty: none
        _check_node_values(label, values)
        return cls(**values)


#: The type each node key takes (``None`` allowed where it is optional).
_NODE_TYPES: dict[str, tuple[type, ...]] = {
    "package": (str,),
    "executable": (str,),
    "name": (str, type(None)),
    "namespace": (str,),
    "parameters": (dict,),
    "remappings": (dict,),
    "arguments": (list,),
    "required": (bool,),
    "ends_run": (bool,),
    "ready": (str, type(None)),
}
_TYPE_WORDS = {
    str: "a string",
    dict: "a mapping",
    list: "a list",
    bool: "true or false",
    type(None): "empty",
}


def _shown(value: Any) -> str:
    """``value`` as a short text for an error message."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _check_node_values(label: str, values: Mapping[str, Any]) -> None:
    """Raise ``ConfigError`` naming the node and key of the first value of a wrong type."""
    for key, types in _NODE_TYPES.items():
        if key in values and not isinstance(values[key], types):
            wanted = " or ".join(_TYPE_WORDS[t] for t in types)
            raise ConfigError(f"node {label}: {key} is {_shown(values[key])}, expected {wanted}")
    for key in ("package", "executable"):
        if not values[key].strip():
            raise ConfigError(f"node {label}: {key} is empty")
    if values.get("ends_run") and values.get("required") is False:
        raise ConfigError(
            f"node {label}: ends_run is true and required false: a node whose end ends the "
            "run must be required, or its failure would leave the set running for good"
        )
    for old, new in values.get("remappings", {}).items():
        if not isinstance(old, str) or not isinstance(new, str) or not old or not new:
            raise ConfigError(
                f"node {label}: remappings maps topic names to topic names, got "
                f"{_shown(old)}: {_shown(new)}"
            )
    for name in values.get("parameters", {}):
        if not isinstance(name, str) or not name:
            raise ConfigError(f"node {label}: parameter name {_shown(name)} is not a name")
    for argument in values.get("arguments", []):
        if not isinstance(argument, str | int | float) or isinstance(argument, bool):
            raise ConfigError(f"node {label}: argument {_shown(argument)} is not a word")
    timeout = values.get("ready_timeout_s", 30.0)
    if (
        isinstance(timeout, bool)
        or not isinstance(timeout, int | float)
        or not math.isfinite(timeout)
        or timeout <= 0
    ):
        raise ConfigError(
            f"node {label}: ready_timeout_s is {_shown(timeout)}, expected a number of "
            "seconds above 0"
        )


def _shipped_configs() -> Path:
    """Where this package's node sets are: the source tree, else the installed share."""
    source = Path(__file__).resolve().parents[1] / "config"
    if source.is_dir():
        return source
    return Path(get_package_share_directory("softarm_bringup")) / "config"


def config_path(name: str | Path) -> Path:
    """A node set by path, or by name among this package's (``sim_campaign[.yaml]``)."""
    given = Path(name)
    if given.exists() or given.is_absolute() or given.parent != Path():
        return given
    stem = given.name if given.suffix in (".yaml", ".yml") else f"{given.name}.yaml"
    return _shipped_configs() / stem


#: The nodes that take the arm (their ``arm`` parameter): what the top-level ``arm:``
#: of a node set reaches.
ARM_NODES = frozenset(
    {
        ("softarm_bag", "recorder"),
        ("softarm_ik", "collector"),
        ("softarm_ik", "ik_controller"),
        ("softarm_sim", "fake_hardware"),
        ("softarm_sim", "fake_valve_board"),
    }
)
#: The nodes that simulate the arm: they take the arm's file (a simulator file or a
#: description), the others its record.
SIMULATORS = frozenset({("softarm_sim", "fake_hardware"), ("softarm_sim", "fake_valve_board")})
#: Where packaged arm files are found by name (``arm: sim_arm``).
_ARM_PACKAGES = ("softarm_common", "softarm_sim")


def arm_path(name: str, base: Path | None = None) -> Path | None:
    """An arm file by path (relative to ``base``, else here) or packaged name; None for ''."""
    if not name:
        return None
    given = Path(name).expanduser()
    candidates = [given] if given.is_absolute() else [*([base / given] if base else []), given]
    for candidate in candidates:
        if candidate.is_file():
            return candidate.resolve()
    if given.parent == Path():
        stem = given.name if given.suffix in (".yaml", ".yml") else f"{given.name}.yaml"
        for package in _ARM_PACKAGES:
            packaged = share_config_path(package, stem)
            if packaged.is_file():
                return packaged
    where = f"{base} or {Path.cwd()}" if base else str(Path.cwd())
    raise ConfigError(
        f"arm {name!r}: no such file (looked in {where}) and no packaged arm of that name "
        "(arm = the packaged description, sim_arm = the packaged simulated arm)"
    )


def resolve_arm(
    entry: str, base: Path | None, specs: list[NodeSpec], where: str
) -> tuple[dict[str, Any], str]:
    """The arm's record, and what the simulator nodes get (its file), for a node set.

    A set with a simulator plays a simulated arm: the file (a simulator file, or a
    description played with the packaged mechanics) with the simulator's ``seed``.
    A set without one drives a real arm, whose description the entry names.
    """
    path = arm_path(entry, base)
    file = "" if path is None else str(path)
    simulators = [s for s in specs if (s.package, s.executable) in SIMULATORS]
    if simulators:
        seeds = {int(s.parameters.get("seed", 0)) for s in simulators}
        if len(seeds) > 1:
            raise ConfigError(f"{where}: the simulators have different seeds {sorted(seeds)}")
        return SimulatorConfig.load(file).record(seeds.pop()), file
    if file and "arm" in read_yaml_mapping(file, "arm file"):
        raise ConfigError(
            f"{where}: arm {file} is a simulator file, but this node set runs no simulator "
            "(fake_hardware): name the arm description of the real arm"
        )
    record = load_arm(file)
    board = description_of(record).board_channels
    if board != tuple(range(len(board))) and any(
        (s.package, s.executable) == ("softarm_driver", "valve_bridge") for s in specs
    ):
        raise ConfigError(
            f"{where}: arm {arm_label(record)} has board_channels {list(board)}, but "
            "valve_bridge drives channel i of a command on board channel i: rewire the "
            "valves in channel order or set board_channels to 0..5"
        )
    return record, file


def load_config(
    path: str | Path,
    overrides: Mapping[str, Any] | None = None,
    arm: str | None = None,
) -> list[NodeSpec]:
    """Read a bringup YAML file: ``namespace``, ``arm``, shared ``parameters``, ``nodes``.

    Shared parameters (for example ``use_sim_time``) go to every node, under its own;
    ``overrides`` maps a node label to parameters that replace the file's. ``arm`` (a
    file or packaged name; replaces the file's ``arm:``, relative to here) is the arm
    of the set: its record reaches every node that takes the arm (``ARM_NODES``), the
    simulators get its file. No node may name an arm of its own.
    """
    file = config_path(path)
    try:
        data = load_yaml(file.read_text())
    except FileNotFoundError:
        shipped = ", ".join(p.stem for p in sorted(_shipped_configs().glob("*.yaml")))
        raise ConfigError(
            f"bringup configuration {path} does not exist (as a path, or as a name in "
            f"{_shipped_configs()}: {shipped})"
        ) from None
    except IsADirectoryError:
        raise ConfigError(f"bringup configuration {file} is a directory, not a file") from None
    except OSError as error:
        raise ConfigError(f"cannot read bringup configuration {file}: {error.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"bringup configuration {file} is not a text file") from None
    except yaml.YAMLError as error:
        raise ConfigError(f"{file}: not valid YAML: {error}") from None
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), list):
        raise ConfigError(f"{file}: expected a mapping with a 'nodes' list")
    unknown = sorted(set(data) - {"namespace", "arm", "parameters", "nodes"})
    if unknown:
        raise ConfigError(
            f"{file}: unknown top-level keys {unknown}; known: arm, namespace, nodes, parameters"
        )
    if not data["nodes"]:
        raise ConfigError(f"{file}: 'nodes' is empty: a bringup must start at least one node")
    namespace = data.get("namespace", "/softarm")
    if not isinstance(namespace, str):
        raise ConfigError(f"{file}: namespace is {_shown(namespace)}, expected a string")
    shared = data.get("parameters") or {}
    if not isinstance(shared, dict):
        raise ConfigError(
            f"{file}: parameters (shared by every node) is {_shown(shared)}, expected a "
            "mapping of name: value"
        )
    specs = []
    for index, entry in enumerate(data["nodes"]):
        try:
            spec = NodeSpec.from_dict(entry, namespace)
        except ConfigError as error:
            raise ConfigError(f"{file}: nodes[{index}]: {error}") from None
        spec.parameters = {**shared, **spec.parameters, **(overrides or {}).get(spec.label, {})}
        if "arm" in spec.parameters and (spec.package, spec.executable) in ARM_NODES:
            raise ConfigError(
                f"{file}: node {spec.label} names an arm of its own; name the arm once, "
                "in the top-level 'arm:' of the node set (or bringup --arm)"
            )
        specs.append(spec)
    labels = [s.label for s in specs]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"{file}: two nodes share a name: {labels}")
    for label in sorted(set(overrides or {}) - set(labels)):
        close = difflib.get_close_matches(label, labels, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ConfigError(
            f"--set names node {label!r}{hint}, which {file} does not start; "
            f"its nodes: {', '.join(labels)}"
        )
    if arm is None:
        entry, base = data.get("arm", ""), file.parent
    else:
        entry, base = arm, None
    if entry is None:
        entry = ""
    if not isinstance(entry, str):
        raise ConfigError(f"{file}: 'arm' must be a file path or packaged name, got {entry!r}")
    record, arm_file = resolve_arm(entry, base, specs, str(file))
    inline = json.dumps(record, sort_keys=True)
    for spec in specs:
        key = (spec.package, spec.executable)
        if key in SIMULATORS:
            spec.parameters["arm"] = arm_file
        elif key in ARM_NODES:
            spec.parameters["arm"] = inline
    return specs


class _Console:
    """Echoes lines from a thread of its own; drops them rather than ever block a node.

    A console that blocks (XOFF, a stalled SSH session) fills the bounded queue and the
    lines beyond are dropped and counted; one that fails (a closed pipe) ends the echo.
    Either way every line is still in the node logs.
    """

    def __init__(self, echo: Callable[[str], None], size: int = 10_000) -> None:
        self._echo = echo
        self._lines: queue.Queue[str] = queue.Queue(size)
        self.dropped = 0
        self.broken = False
        threading.Thread(target=self._run, name="console", daemon=True).start()

    def say(self, line: str) -> None:
        """Echo ``line`` soon, or drop it if the console is behind or gone."""
        if self.broken:
            return
        try:
            self._lines.put_nowait(line)
        except queue.Full:
            self.dropped += 1

    def flush(self, timeout_s: float = 2.0) -> None:
        """Wait, at most ``timeout_s``, until every line said so far is echoed (or dropped)."""
        deadline = time.monotonic() + timeout_s
        while self._lines.unfinished_tasks and not self.broken and time.monotonic() < deadline:
            time.sleep(0.01)

    def _run(self) -> None:
        shown = 0
        while True:
            line = self._lines.get()
            try:
                if self.dropped > shown:
                    self._echo(
                        f"[bringup] {self.dropped - shown} lines not echoed (the console "
                        "fell behind); every line is in the node logs"
                    )
                    shown = self.dropped
                self._echo(line)
            except Exception:  # any failure of the console (EIO, EPIPE) ends the echo
                self.broken = True
                return
            finally:
                self._lines.task_done()


class _Child:
    """One running node: its process, and a thread copying its output to log and console."""

    def __init__(self, spec: NodeSpec, log_dir: Path, echo: _Console | None):
        self.spec = spec
        self.log_path = log_dir / f"{spec.label}.log"
        params = None
        if spec.parameters:
            params = write_params_file(log_dir / f"{spec.label}.params.yaml", spec.parameters)
        self.command = node_command(
            [find_executable(spec.package, spec.executable), *spec.arguments],
            namespace=spec.namespace,
            name=spec.name,
            remap=spec.remappings,
            params_file=params,
        )
        self.process = subprocess.Popen(
            self.command,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            start_new_session=True,
            preexec_fn=_die_with_parent if sys.platform == "linux" else None,  # noqa: PLW1509
        )
        self._log: IO[bytes] = self.log_path.open("wb")
        self._echo = echo
        self._ready = threading.Event()
        if spec.ready is None:
            self._ready.set()
        self._thread = threading.Thread(target=self._copy, daemon=True)
        self._thread.start()

    def _copy(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self._log.write(line)
            self._log.flush()
            if not self._ready.is_set() and self.spec.ready in line.decode(errors="replace"):
                self._ready.set()
            if self._echo is not None:
                self._echo.say(f"[{self.spec.label}] {line.decode(errors='replace').rstrip()}")

    def wait_ready(self, stop: threading.Event) -> None:
        """Block until the node said it is ready; raise if it died, took too long or ``stop``."""
        deadline = time.monotonic() + self.spec.ready_timeout_s
        while not self._ready.wait(0.05):
            if stop.is_set():
                raise _InterruptedError
            if self.process.poll() is not None:
                raise NodeFailedError(
                    f"{self.spec.label} exited with code {self.process.returncode} before "
                    f"it was ready; its log: {self.log_path}"
                )
            if time.monotonic() > deadline:
                raise NodeFailedError(
                    f"{self.spec.label} did not log {self.spec.ready!r} within "
                    f"{self.spec.ready_timeout_s} s; its log: {self.log_path}"
                )

    def stop(self, timeout: float) -> int:
        """SIGINT, then SIGTERM, then SIGKILL, each after ``timeout``; return the exit code."""
        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if self.process.poll() is not None:
                break
            self.process.send_signal(signum)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        code = self.process.wait()
        self._thread.join(timeout=5)
        self._log.close()
        return code


class Supervisor:
    """Runs a node set until a node ends the run, a required node fails, or a signal.

    ``run()`` returns 0 for a clean end (a node marked ``ends_run`` exited 0, or a
    SIGINT/SIGTERM/SIGHUP to a set that has no such node), 130 (``EXIT_INTERRUPTED``)
    when a signal stopped the set before its ``ends_run`` node was done (its bag is not a
    whole run), and raises ``NodeFailedError`` when a required node failed: it exited
    while the set ran (with any code, unless it ends the run and exited 0), or it did not
    stop cleanly (an exit code other than 0 or 130, or killed). An optional node's exit
    is said on standard error and the set goes on.
    """

    def __init__(
        self,
        specs: Iterable[NodeSpec],
        log_dir: str | Path,
        *,
        echo: Callable[[str], None] | None = print,
        stop_timeout_s: float = 10.0,
    ) -> None:
        self.specs = list(specs)
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._echo = None if echo is None else _Console(echo)
        #: The supervisor's own lines: never written from the supervising thread, which a
        #: stalled console would stop.
        self._notes = _Console(print_to_stderr)
        self._stop_timeout_s = stop_timeout_s
        self._children: list[_Child] = []
        self._stop = threading.Event()
        self.exit_codes: dict[str, int] = {}

    def start(self) -> None:
        """Start every node in order, each once the one before is ready.

        On a failure to start, the nodes already running are stopped again.
        """
        try:
            for spec in self.specs:
                if self._stop.is_set():
                    raise _InterruptedError  # a command source must not start after it
                child = _Child(spec, self.log_dir, self._echo)
                self._children.append(child)
                child.wait_ready(self._stop)
        except BaseException:
            self.stop()
            raise

    def request_stop(self) -> None:
        """Ask ``run()`` to stop the set (safe from a signal handler or another thread)."""
        self._stop.set()

    def run(self, *, poll_s: float = 0.1, timeout_s: float | None = None) -> int:
        """Start the set if needed, supervise it, stop it; see the class docstring."""
        # Before the start: a signal while the nodes start stops them in order too.
        previous = (
            {
                sig: signal.signal(sig, lambda *_: self.request_stop())
                for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
            }
            if threading.current_thread() is threading.main_thread()
            else {}
        )
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        failure: str | None = None
        try:
            if not self._children:
                self.start()
            failure = self._supervise(poll_s, deadline, timeout_s)
        except _InterruptedError:
            pass
        finally:
            interrupted = self._stop.is_set()
            self.stop()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            # What the nodes said while stopping reaches the console before the result.
            for console in (self._echo, self._notes):
                if console is not None:
                    console.flush()
        if failure is None:
            failure = self._unclean_stop()
        if failure is not None:
            raise NodeFailedError(failure)
        ends_run = {spec.label for spec in self.specs if spec.ends_run}
        # Not started (a signal during the start) is not finished either.
        unfinished = any(self.exit_codes.get(label) != 0 for label in ends_run)
        return EXIT_INTERRUPTED if interrupted and unfinished else 0

    def _supervise(
        self, poll_s: float, deadline: float | None, timeout_s: float | None
    ) -> str | None:
        """Watch the set until it ends, a required node fails or a stop; the failure or None."""
        said: set[str] = set()
        while not self._stop.wait(poll_s):
            if deadline is not None and time.monotonic() > deadline:
                return f"the run did not finish within {timeout_s} s"
            ended = [c for c in self._children if c.process.poll() is not None]
            finished = False
            for child in ended:
                code = child.process.returncode
                if child.spec.ends_run and code == 0:
                    finished = True
                elif child.spec.required:
                    how = "" if code else " while the set ran (a required node runs to the end)"
                    return (
                        f"{child.spec.label} exited with code {code}{how}; its log: "
                        f"{child.log_path}"
                    )
                elif child.spec.label not in said:
                    said.add(child.spec.label)
                    self._notes.say(
                        f"bringup: {child.spec.label} exited with code {code} (not required: "
                        f"the set goes on); its log: {child.log_path}"
                    )
            if finished:
                return None
        return None

    def _unclean_stop(self) -> str | None:
        """The first required node that did not stop cleanly, said as a failure, or None."""
        for spec in self.specs:
            code = self.exit_codes.get(spec.label)
            if spec.required and code is not None and code not in CLEAN_STOP_CODES:
                how = f"killed by signal {-code}" if code < 0 else f"exited with code {code}"
                return (
                    f"{spec.label} did not stop cleanly ({how}); its log: "
                    f"{self.log_dir / (spec.label + '.log')}"
                )
        return None

    def stop(self) -> dict[str, int]:
        """Stop every node, newest first; return their exit codes."""
        while self._children:
            child = self._children.pop()
            self.exit_codes[child.spec.label] = child.stop(self._stop_timeout_s)
        return self.exit_codes


def print_to_stderr(line: str) -> None:
    """Echo a child's line on standard error (keeps standard output for results)."""
    print(line, file=sys.stderr, flush=True)


def say_safely(line: str) -> None:
    """Print a line of the command's own on standard output; a console gone is no error.

    The run's exit code must not be lost to a closed pipe or a hung-up terminal.
    """
    with contextlib.suppress(OSError):
        print(line, flush=True)
