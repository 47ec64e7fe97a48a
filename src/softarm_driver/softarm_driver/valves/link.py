"""Talking to a valve board over Modbus: TCP or RTU, timeouts, faults, reconnection.

``ModbusValves`` is the request layer: one synchronous pymodbus client, each
request bounded by ``io_timeout_s``, every failure (timeout, exception
response, malformed reply, lost connection) raised as ``DeviceError``.
``ValveLink`` owns it on a worker thread, so a slow or dead board never blocks
the caller: it writes the latest submitted setpoints and enable state (each
count checked against the limit on the board's own scale first), reads the
sensors and the enable coil back, and while vented reads the setpoints back
too: a vent the board did not take is a fault. On a fault, and on any other
exception in the worker (logged with its traceback through ``last_traceback``),
it vents what it will write, closes the connection and reconnects with
exponential backoff. After a fault it keeps writing vent until the caller
submits an output that has seen the fault (``fault_generation``), so an output
computed before the fault can never be applied after reconnection; nor can a
cycle that was under way when the fault came: it stops before its next write
(a request already sent may still land; a cleared coil keeps the valves shut).

With ``watch_caller``, the link also watches its caller: when an enabled output
has not been submitted again for ``stale_after_s`` (the caller's decision loop
stalled, while this thread still runs), it vents on its own and records a
fault, as the caller does for a stuck link.

With an end effector (``EffectorConfig``), each cycle also writes its output when it
changes and reads it back; ``Readback`` carries what was written and what was read,
for the caller to compare. Whenever the link vents on its own (a fault, a stuck
worker, an emergency vent, stop) it applies the effector's fault rule: ``release``
writes the output off (and the vent is confirmed only when it reads back off),
``hold`` leaves it as it was.

The caller watches the worker with ``alive`` and ``last_cycle_age_s``: a
worker that died or stopped cycling is a fault the caller declares
(``declare_fault``) and vents through a connection of its own
(``emergency_vent``). A dead worker is restarted on its client (``restart``). A
stuck one is replaced (``replace``) by a new worker on a new client, since its
request may never return (a wedged driver, a half-open socket no timeout covers);
the stuck thread, if its request does return, makes no further request, changes
nothing the link shares, closes its own client and ends. At most
``MAX_BLOCKED_WORKERS`` replaced workers may be blocked at once (each holds a
connection): past that, ``replace`` refuses and the link stays vented with its
stuck worker, which carries on if its request returns.
"""

from __future__ import annotations

import logging
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.constants import ExcCodes
from pymodbus.exceptions import ModbusException

from softarm_common.channels import N_CHANNELS
from softarm_common.errors import CommandRejectedError, ConfigError, SoftarmError
from softarm_driver.valves.effector import EffectorConfig
from softarm_driver.valves.registers import EffectorOutput, RegisterMap

TRANSPORTS = ("tcp", "rtu")

_T = TypeVar("_T")


class DeviceError(SoftarmError):
    """A request to the valve board failed: timeout, exception response or lost link."""


class _SupersededError(Exception):
    """The worker's cycle is void: a fault came since its output was taken, or it was replaced."""


def quiet_pymodbus() -> None:
    """Silence pymodbus's own logging: our callers report every fault themselves."""
    logging.getLogger("pymodbus").setLevel(logging.CRITICAL)


@dataclass(frozen=True)
class LinkConfig:
    """How to reach the board; each field is a valve_bridge parameter of the same name."""

    transport: str = "tcp"
    host: str = "127.0.0.1"
    port: int = 502
    serial_port: str = "/dev/ttyUSB0"
    baudrate: int = 115200
    #: Bound on connecting and on each request's answer, seconds.
    io_timeout_s: float = 0.1
    #: First and longest wait between reconnection attempts, seconds (doubling).
    reconnect_backoff_min_s: float = 0.1
    reconnect_backoff_max_s: float = 5.0
    #: Longest time between two write/read cycles when nothing new is submitted.
    period_s: float = 0.05

    def __post_init__(self) -> None:
        if self.transport not in TRANSPORTS:
            raise ConfigError(f"transport {self.transport!r}: use one of {', '.join(TRANSPORTS)}")
        if not 0 < self.reconnect_backoff_min_s <= self.reconnect_backoff_max_s:
            raise ConfigError(
                "reconnect_backoff_min_s must be positive and at most reconnect_backoff_max_s "
                f"({self.reconnect_backoff_min_s} > {self.reconnect_backoff_max_s})"
            )
        if not (self.io_timeout_s > 0 and self.period_s > 0):
            raise ConfigError("io_timeout_s and period_s must be positive")

    def where(self) -> str:
        """The board's address, for messages."""
        if self.transport == "tcp":
            return f"modbus tcp {self.host}:{self.port}"
        return f"modbus rtu {self.serial_port} at {self.baudrate} baud"


class ModbusValves:
    """Synchronous requests to one board; every failure is a ``DeviceError``."""

    def __init__(self, config: LinkConfig, register_map: RegisterMap) -> None:
        self.config = config
        self.map = register_map
        quiet_pymodbus()
        if config.transport == "tcp":
            self._client = ModbusTcpClient(
                config.host, port=config.port, timeout=config.io_timeout_s, retries=0
            )
        else:
            try:
                self._client = ModbusSerialClient(
                    config.serial_port,
                    baudrate=config.baudrate,
                    timeout=config.io_timeout_s,
                    retries=0,
                )
            except RuntimeError as error:
                raise ConfigError(
                    f"transport 'rtu' needs pyserial ({error}); pip install pyserial"
                ) from None

    def connect(self) -> None:
        """Open the connection (a no-op when open)."""
        if not self._client.connect():
            raise DeviceError(f"{self.config.where()}: cannot connect")

    def close(self) -> None:
        """Close the connection; the next request reconnects."""
        self._client.close()

    def write_setpoints(self, counts: list[int]) -> None:
        """Write the six setpoint registers (callers check them with ``check_counts`` first)."""
        self._call(
            "writing setpoints", self._client.write_registers, self.map.setpoint_address, counts
        )

    def write_enable(self, enabled: bool) -> None:
        """Set or clear the enable coil."""
        self._call(
            "writing the enable coil", self._client.write_coil, self.map.enable_coil, enabled
        )

    def read_measured(self) -> list[int]:
        """Read the six measured-pressure input registers, as counts."""
        reply = self._call(
            "reading measured pressures",
            self._client.read_input_registers,
            self.map.measured_address,
            count=N_CHANNELS,
        )
        registers = getattr(reply, "registers", None)
        if registers is None or len(registers) != N_CHANNELS:
            raise DeviceError(f"{self.config.where()}: measured pressures: reply {reply}")
        return list(reply.registers)

    def read_enable(self) -> bool:
        """Read the enable coil back."""
        reply = self._call(
            "reading the enable coil", self._client.read_coils, self.map.enable_coil, count=1
        )
        bits = getattr(reply, "bits", None)
        if not bits:
            raise DeviceError(
                f"{self.config.where()}: reading the enable coil: malformed reply with no bits "
                f"({reply})"
            )
        return bool(bits[0])

    def write_effector(self, output: EffectorOutput, on: bool) -> None:
        """Write the end effector's output: its coil, or its register's on value or 0."""
        if output.target == "coil":
            self._call("writing the effector coil", self._client.write_coil, output.address, on)
        else:
            self._call(
                "writing the effector register",
                self._client.write_register,
                output.address,
                output.encode(on),
            )

    def read_effector(self, output: EffectorOutput) -> int:
        """Read the end effector's output back: the coil as 0 or 1, or the register's value."""
        if output.target == "coil":
            reply = self._call(
                "reading the effector coil", self._client.read_coils, output.address, count=1
            )
            bits = getattr(reply, "bits", None)
            if not bits:
                raise DeviceError(
                    f"{self.config.where()}: reading the effector coil: malformed reply ({reply})"
                )
            return int(bool(bits[0]))
        reply = self._call(
            "reading the effector register",
            self._client.read_holding_registers,
            output.address,
            count=1,
        )
        registers = getattr(reply, "registers", None)
        if not registers:
            raise DeviceError(
                f"{self.config.where()}: reading the effector register: reply {reply}"
            )
        return int(registers[0])

    def read_setpoints(self) -> list[int]:
        """Read the six setpoint holding registers back, as counts."""
        reply = self._call(
            "reading setpoints back",
            self._client.read_holding_registers,
            self.map.setpoint_address,
            count=N_CHANNELS,
        )
        registers = getattr(reply, "registers", None)
        if registers is None or len(registers) != N_CHANNELS:
            raise DeviceError(f"{self.config.where()}: reading setpoints back: reply {reply}")
        return list(registers)

    def vent_and_verify(self, release: EffectorOutput | None = None) -> None:
        """Clear the coil, zero the setpoints, read both back; ``DeviceError`` if not cleared.

        With ``release``, the end effector's output is turned off and read back too.
        """
        self.write_enable(False)
        self.write_setpoints([0] * N_CHANNELS)
        self.check_vented(self.read_enable(), self.read_setpoints())
        if release is not None:
            self.write_effector(release, False)
            raw = self.read_effector(release)
            if release.decode(raw) is not False:
                raise DeviceError(
                    f"{self.config.where()}: effector release not confirmed: "
                    f"{release.where()} reads back {raw}"
                )

    def check_vented(self, coil: bool, setpoints: list[int]) -> None:
        """Raise ``DeviceError`` unless the coil read back is off and every setpoint zero."""
        if coil or any(setpoints):
            raise DeviceError(
                f"{self.config.where()}: vent not confirmed: the board reads back coil "
                f"{'on' if coil else 'off'}, setpoints {setpoints}"
            )

    def _call(self, what: str, request: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        try:
            reply = request(*args, device_id=self.map.unit_id, **kwargs)
        except (ModbusException, OSError) as error:
            self.close()
            raise DeviceError(f"{self.config.where()}: {what}: {error}") from None
        if reply.isError():
            code = getattr(reply, "exception_code", None)
            try:
                name = ExcCodes(code).name
            except ValueError:
                name = str(code)
            raise DeviceError(
                f"{self.config.where()}: {what}: exception response {name} "
                f"(unit {self.map.unit_id})"
            )
        return reply


@dataclass(frozen=True)
class Readback:
    """What the board last reported, and when (``time.monotonic`` seconds).

    ``written_kpa`` is what the cycle wrote, on the board's own scale (zeros
    while vented): what the measured pressures should approach. With an end
    effector, ``effector_written`` is the state the cycle asked of its output and
    ``effector_raw`` the value read back after it (both None without one).
    """

    measured_kpa: np.ndarray
    board_enabled: bool
    monotonic_s: float
    written_kpa: np.ndarray
    effector_written: bool | None = None
    effector_raw: int | None = None


@dataclass(frozen=True)
class _Output:
    setpoint_kpa: np.ndarray
    enabled: bool
    effector_on: bool = False


#: Requests in the longest cycle (setpoints, coil, measured, coil back, setpoints back).
REQUESTS_PER_CYCLE = 5
#: Requests an end effector adds to a cycle (its output written, and read back).
EFFECTOR_REQUESTS = 2
#: Most replaced workers that may still be blocked in a request at once; each holds a
#: connection, and a board or driver that wedges every connection would pile them up.
MAX_BLOCKED_WORKERS = 3


class _Worker:
    """One worker thread and what only it touches: its client, its caches, its cycle.

    The link's current worker is the only one that may make a request or change
    what the link shares; a replaced one checks that (``ValveLink._still_current``)
    before each request and under ``_cond`` before each change, so it can never
    clobber its successor's state.
    """

    def __init__(self, valves: ModbusValves, run: Callable[[_Worker], None], name: str) -> None:
        self.valves = valves
        #: The enable coil and the effector output as this worker last wrote them.
        self.coil: bool | None = None
        self.effector_value: bool | None = None
        #: The fault generation of the output this worker's cycle is writing.
        self.cycle_generation = 0
        self.thread = threading.Thread(target=run, args=(self,), name=name, daemon=True)


class ValveLink:
    """Keeps a board at the latest submitted output from a worker thread."""

    def __init__(
        self,
        valves: ModbusValves,
        limit_kpa: float,
        effector: EffectorConfig | None = None,
        *,
        watch_caller: bool = False,
    ) -> None:
        self._config = valves.config
        self._map = valves.map
        self._limit_kpa = limit_kpa
        self._effector = effector if effector is not None and effector.present else None
        if self._effector is not None:
            self._map.check_effector(self._effector.output)
        self._cond = threading.Condition()
        self._output = _Output(np.zeros(N_CHANNELS), False)
        self._pending = False
        self._stop = False
        self._workers_made = 0
        self._worker = self._new_worker(valves)
        #: Replaced workers whose thread has not ended (blocked in a request, or ending).
        self._replaced: list[_Worker] = []
        self._connected = False
        self._fault_generation = 0
        self._board_drops = 0
        self._last_error = ""
        self._last_traceback = ""
        self._readback: Readback | None = None
        self._last_cycle_s: float | None = None
        self._watch_caller = watch_caller
        self._last_submit_s = time.monotonic()
        self.cycles = 0
        self.reconnects = 0
        self.restarts = 0
        self.replacements = 0

    # ----- caller side (any thread)
    @property
    def connected(self) -> bool:
        """True while the last request to the board succeeded."""
        with self._cond:
            return self._connected

    @property
    def alive(self) -> bool:
        """True while the current worker thread runs (False before ``start`` and after it died)."""
        return self._worker.thread.is_alive()

    @property
    def blocked_workers(self) -> int:
        """Replaced workers whose thread has not ended yet (each may hold a connection)."""
        with self._cond:
            return len(self._replaced)

    @property
    def period_s(self) -> float:
        """Longest time between two cycles when nothing new is submitted, s."""
        return self._config.period_s

    @property
    def stale_after_s(self) -> float:
        """How long a healthy, connected link can go without a complete cycle."""
        requests = REQUESTS_PER_CYCLE + (EFFECTOR_REQUESTS if self._effector else 0)
        return 2.0 * (requests * self._config.io_timeout_s + self._config.period_s)

    def last_cycle_age_s(self, now_s: float | None = None) -> float | None:
        """Seconds (``time.monotonic``) since the last complete cycle; None before the first."""
        with self._cond:
            last = self._last_cycle_s
        if last is None:
            return None
        return (time.monotonic() if now_s is None else now_s) - last

    @property
    def fault_generation(self) -> int:
        """How many faults so far; submit with the value you last saw."""
        with self._cond:
            return self._fault_generation

    @property
    def board_drops(self) -> int:
        """How many times the board cleared its enable coil while we held it set."""
        with self._cond:
            return self._board_drops

    @property
    def last_error(self) -> str:
        """The last fault's message."""
        with self._cond:
            return self._last_error

    @property
    def last_traceback(self) -> str:
        """The traceback of the last unexpected exception in the worker ('' if none)."""
        with self._cond:
            return self._last_traceback

    def readback(self) -> Readback | None:
        """The latest sensor reading and coil state, or None before the first."""
        with self._cond:
            return self._readback

    def submit(
        self,
        setpoint_kpa: np.ndarray,
        enabled: bool,
        fault_generation: int,
        effector_on: bool = False,
    ) -> bool:
        """Ask for ``setpoint_kpa`` (six kPa) with the coil ``enabled``; False if refused.

        ``effector_on`` is the end effector's output (ignored without one). Refused
        when ``fault_generation`` is older than the link's: the output was decided
        before a fault the caller has not handled yet.
        """
        output = _Output(np.array(setpoint_kpa, dtype=float), bool(enabled), bool(effector_on))
        with self._cond:
            if fault_generation != self._fault_generation:
                return False
            self._output = output
            self._last_submit_s = time.monotonic()
            self._pending = True
            self._cond.notify_all()
        return True

    def declare_fault(self, message: str) -> None:
        """Record a fault the caller found (a dead or stuck worker): vent from now on."""
        with self._cond:
            self._connected = False
            self._fault_generation += 1
            self._last_error = message
            self._output = self._vent_output()
            self._pending = True
            self._worker.coil = None
            self._worker.effector_value = None
            self._readback = None
            self._cond.notify_all()

    def start(self) -> ValveLink:
        """Start the worker thread."""
        self._worker.thread.start()
        return self

    def restart(self) -> bool:
        """Start a new worker if the last one died; True if one was started.

        The new worker takes over the dead one's client: nothing else uses it.
        """
        with self._cond:
            if self._stop or self.alive:
                return False
            self.restarts += 1
            self._worker = self._new_worker(self._worker.valves)
            self._cond.notify_all()
        self.start()
        return True

    def replace(self) -> bool:
        """Replace a stuck worker by a new one on a new client; True if one was started.

        Call it after ``declare_fault`` (and ``emergency_vent``): the new worker
        connects and vents until an output with the new fault generation is
        submitted. The stuck worker's client is never used again; if its request
        returns, the thread makes no further request, changes nothing the link
        shares, closes that client and ends. That request, already sent, may still
        land late: the new worker writes the setpoints over it every cycle and reads
        the coil back (a coil it did not write is a board drop or a vent not
        confirmed: both vent). Refused while stopping, when the worker is not
        running (``restart`` a dead one), and while ``MAX_BLOCKED_WORKERS`` replaced
        workers are still blocked: the link then stays as it is, vented by the
        fault, with its stuck worker.
        """
        with self._cond:
            if self._stop or not self.alive or len(self._replaced) >= MAX_BLOCKED_WORKERS:
                return False
            self._replaced.append(self._worker)
            self.replacements += 1
            self._worker = self._new_worker(ModbusValves(self._config, self._map))
            self._cond.notify_all()
        self.start()
        return True

    def emergency_vent(self) -> bool:
        """Vent through a connection of its own (the worker's may be stuck); True if confirmed.

        Blocks for at most a few ``io_timeout_s``. The failure's message goes to
        ``last_error``.
        """
        valves = ModbusValves(self._config, self._map)
        try:
            valves.connect()
            valves.vent_and_verify(self._released())
        except DeviceError as error:
            with self._cond:
                self._last_error = f"emergency vent failed: {error}"
            return False
        finally:
            valves.close()
        return True

    def stop_and_vent(self) -> bool:
        """Stop the worker, clear the coil and zero the setpoints; True if the board took it."""
        with self._cond:
            self._stop = True
            self._output = self._vent_output()
            self._cond.notify_all()
            worker = self._worker
        if worker.thread.ident is not None:
            worker.thread.join(self._config.io_timeout_s * 8 + self._config.period_s + 1.0)
        if self.alive:  # stuck in a request: its connection cannot be trusted
            return self.emergency_vent()
        valves = worker.valves
        try:
            valves.connect()
            valves.vent_and_verify(self._released())
        except DeviceError as error:
            with self._cond:
                self._last_error = str(error)
            return False
        finally:
            valves.close()
        return True

    def _released(self) -> EffectorOutput | None:
        """The effector output a vent turns off: None without one or under ``hold``."""
        effector = self._effector
        if effector is None or effector.holds_on_fault:
            return None
        return effector.output

    def _vent_output(self) -> _Output:
        """Vent, with the effector as its fault rule says (call holding ``_cond``)."""
        hold = self._effector is not None and self._effector.holds_on_fault
        return _Output(np.zeros(N_CHANNELS), False, hold and self._output.effector_on)

    # ----- worker
    def _new_worker(self, valves: ModbusValves) -> _Worker:
        """A worker on ``valves``, not started; its thread's name numbers it for logs."""
        self._workers_made += 1
        return _Worker(valves, self._run, f"valve-link-{self._workers_made}")

    def _runs(self, worker: _Worker) -> bool:
        """True while ``worker`` should go on: not stopping, and not replaced (hold ``_cond``)."""
        return not self._stop and worker is self._worker

    def _run(self, worker: _Worker) -> None:
        """The worker thread: serve until stopped or replaced, then close its client."""
        try:
            self._serve(worker)
        finally:
            worker.valves.close()
            with self._cond:
                if worker in self._replaced:
                    self._replaced.remove(worker)

    def _serve(self, worker: _Worker) -> None:
        backoff = self._config.reconnect_backoff_min_s
        while True:
            try:
                with self._cond:
                    if not self._runs(worker):
                        return
                    connected = self._connected
                if not connected:
                    if self._reconnect(worker):
                        backoff = self._config.reconnect_backoff_min_s
                    else:
                        with self._cond:
                            self._cond.wait_for(lambda: not self._runs(worker), timeout=backoff)
                        backoff = min(backoff * 2, self._config.reconnect_backoff_max_s)
                    continue
                with self._cond:
                    self._cond.wait_for(
                        lambda: self._pending or not self._runs(worker), self._config.period_s
                    )
                    if not self._runs(worker):
                        return
                    self._check_caller()
                    output, self._pending = self._output, False
                    worker.cycle_generation = self._fault_generation
                self._cycle(worker, output)
            except Exception as error:  # any failure here is a device fault
                self._fault(
                    worker,
                    f"{self._config.where()}: link thread: {type(error).__name__}: {error}",
                    traceback.format_exc(),
                )
                with self._cond:
                    self._cond.wait_for(lambda: not self._runs(worker), timeout=backoff)
                backoff = min(backoff * 2, self._config.reconnect_backoff_max_s)

    def _reconnect(self, worker: _Worker) -> bool:
        try:
            worker.valves.connect()
        except DeviceError as error:
            with self._cond:
                if worker is self._worker:
                    self._last_error = str(error)
            return False
        with self._cond:
            worker.coil = None
            worker.effector_value = None
            output = self._output
            worker.cycle_generation = self._fault_generation
        self._cycle(worker, output)
        with self._cond:
            if worker is not self._worker:
                return False
            if self._connected:
                self.reconnects += 1
            return self._connected

    def _cycle(self, worker: _Worker, output: _Output) -> None:
        """One write of ``output`` and one read back; a failure is a fault."""
        try:
            measured, board_enabled, written = self._exchange(worker, output)
            effector_raw = self._exchange_effector(worker, output.effector_on)
        except (DeviceError, CommandRejectedError) as error:
            self._fault(worker, str(error))
            return
        except _SupersededError:
            return  # the fault vents from the next cycle on; a replaced worker ends
        now = time.monotonic()
        effector_written = None if self._effector is None else output.effector_on
        with self._cond:
            if worker is not self._worker or worker.cycle_generation != self._fault_generation:
                return  # a reading of a void cycle: neither fresh nor a connection
            self.cycles += 1
            self._last_cycle_s = now
            self._readback = Readback(
                measured, board_enabled, now, written, effector_written, effector_raw
            )
            if output.enabled and not board_enabled:
                # The board vented itself (a local e-stop): never set the coil again
                # on an output decided before the caller has handled this.
                self._board_drops += 1
                self._fault_generation += 1
                self._last_error = f"{self._config.where()}: the board cleared its enable coil"
                self._output = self._vent_output()
                worker.coil = False
            self._connected = True

    def _exchange(self, worker: _Worker, output: _Output) -> tuple[np.ndarray, bool, np.ndarray]:
        """Write ``output``, read back; return measured kPa, the coil, what was written (kPa)."""
        valves = worker.valves
        if not output.enabled:
            if worker.coil is not False:
                self._ask(worker, valves.write_enable, False)
                worker.coil = False
            self._ask(worker, valves.write_setpoints, [0] * N_CHANNELS)
            measured = self._map.counts_to_kpa(self._ask(worker, valves.read_measured))
            board_enabled = self._ask(worker, valves.read_enable)
            valves.check_vented(board_enabled, self._ask(worker, valves.read_setpoints))
            return measured, board_enabled, np.zeros(N_CHANNELS)
        counts = self._map.kpa_to_counts(output.setpoint_kpa, self._limit_kpa)
        counts = self._map.check_counts(counts, self._limit_kpa)
        self._ask(worker, valves.write_setpoints, counts, energizes=True)
        if worker.coil is not True:
            self._ask(worker, valves.write_enable, True, energizes=True)
            worker.coil = True
        measured = self._map.counts_to_kpa(self._ask(worker, valves.read_measured))
        board_enabled = self._ask(worker, valves.read_enable)
        return measured, board_enabled, self._map.board_kpa(counts)

    def _exchange_effector(self, worker: _Worker, on: bool) -> int | None:
        """Write the effector's output if it changed, read it back; None without one."""
        effector = self._effector
        if effector is None:
            return None
        valves = worker.valves
        if worker.effector_value != on:
            self._ask(worker, valves.write_effector, effector.output, on, energizes=on)
            worker.effector_value = on
        return self._ask(worker, valves.read_effector, effector.output)

    def _ask(
        self, worker: _Worker, request: Callable[..., _T], *args: Any, energizes: bool = False
    ) -> _T:
        """Make ``request`` on the worker's client, if it may still (``_still_current``)."""
        self._still_current(worker, energizes)
        return request(*args)

    def _still_current(self, worker: _Worker, energizes: bool) -> None:
        """Raise ``_SupersededError`` if ``worker`` may not make its next request.

        A replaced worker may make none: its successor owns the board. The current
        one may always vent and read, but may not set a setpoint, the coil or the
        effector on once a fault has come since its cycle's output was taken.
        """
        with self._cond:
            if worker is not self._worker or (
                energizes and worker.cycle_generation != self._fault_generation
            ):
                raise _SupersededError

    def _check_caller(self) -> None:
        """With ``watch_caller``: vent when an enabled output is not renewed (hold ``_cond``)."""
        if not (self._watch_caller and self._output.enabled):
            return
        silent_s = time.monotonic() - self._last_submit_s
        if silent_s <= self.stale_after_s:
            return
        self._fault_generation += 1
        self._last_error = (
            f"{self._config.where()}: no decision from the bridge for {silent_s:.2f} s "
            f"(bound {self.stale_after_s:.2f} s): the link vented on its own"
        )
        self._output = self._vent_output()

    def _fault(self, worker: _Worker, message: str, trace: str = "") -> None:
        """Close the worker's client; record the fault and vent, unless it was replaced."""
        try:
            worker.valves.close()
        finally:
            with self._cond:
                if worker is self._worker:
                    self._connected = False
                    self._fault_generation += 1
                    self._last_error = message
                    self._last_traceback = trace
                    self._output = self._vent_output()
                    self._pending = False
                    worker.coil = None
                    worker.effector_value = None
                    self._readback = None
