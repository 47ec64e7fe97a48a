"""Talking to a valve board over Modbus: TCP or RTU, timeouts, faults, reconnection.

``ModbusValves`` is the request layer: one synchronous pymodbus client, each
request bounded by ``io_timeout_s``, every failure (timeout, exception
response, lost connection) raised as ``DeviceError``. ``ValveLink`` owns it on
a worker thread, so a slow or dead board never blocks the caller: it writes the
latest submitted setpoints and enable state, reads the sensors and the enable
coil back, and on a fault vents what it will write, closes the connection and
reconnects with exponential backoff. After a fault it keeps writing vent until
the caller submits an output that has seen the fault (``fault_generation``), so
an output computed before the fault can never be applied after reconnection.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymodbus.client import ModbusSerialClient, ModbusTcpClient
from pymodbus.constants import ExcCodes
from pymodbus.exceptions import ModbusException

from softarm_common.channels import N_CHANNELS
from softarm_common.errors import ConfigError, SoftarmError
from softarm_driver.valves.registers import RegisterMap

TRANSPORTS = ("tcp", "rtu")


class DeviceError(SoftarmError):
    """A request to the valve board failed: timeout, exception response or lost link."""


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
        """Write the six setpoint registers."""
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
        if len(reply.registers) != N_CHANNELS:
            raise DeviceError(f"{self.config.where()}: {len(reply.registers)} measured registers")
        return list(reply.registers)

    def read_enable(self) -> bool:
        """Read the enable coil back."""
        reply = self._call(
            "reading the enable coil", self._client.read_coils, self.map.enable_coil, count=1
        )
        return bool(reply.bits[0])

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
    """What the board last reported, and when (``time.monotonic`` seconds)."""

    measured_kpa: np.ndarray
    board_enabled: bool
    monotonic_s: float


@dataclass(frozen=True)
class _Output:
    setpoint_kpa: np.ndarray
    enabled: bool


_VENT = _Output(np.zeros(N_CHANNELS), False)


class ValveLink:
    """Keeps a board at the latest submitted output from a worker thread."""

    def __init__(self, valves: ModbusValves, limit_kpa: float) -> None:
        self._valves = valves
        self._config = valves.config
        self._map = valves.map
        self._limit_kpa = limit_kpa
        self._cond = threading.Condition()
        self._output = _VENT
        self._pending = False
        self._stop = False
        self._thread: threading.Thread | None = None
        self._connected = False
        self._fault_generation = 0
        self._board_drops = 0
        self._last_error = ""
        self._readback: Readback | None = None
        self._coil: bool | None = None
        self.cycles = 0
        self.reconnects = 0

    # ----- caller side (any thread)
    @property
    def connected(self) -> bool:
        """True while the last request to the board succeeded."""
        with self._cond:
            return self._connected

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

    def readback(self) -> Readback | None:
        """The latest sensor reading and coil state, or None before the first."""
        with self._cond:
            return self._readback

    def submit(self, setpoint_kpa: np.ndarray, enabled: bool, fault_generation: int) -> bool:
        """Ask for ``setpoint_kpa`` (six kPa) with the coil ``enabled``; False if refused.

        Refused when ``fault_generation`` is older than the link's: the output
        was decided before a fault the caller has not handled yet.
        """
        output = _Output(np.array(setpoint_kpa, dtype=float), bool(enabled))
        with self._cond:
            if fault_generation != self._fault_generation:
                return False
            self._output = output
            self._pending = True
            self._cond.notify_all()
        return True

    def start(self) -> ValveLink:
        """Start the worker thread."""
        self._thread = threading.Thread(target=self._run, name="valve-link", daemon=True)
        self._thread.start()
        return self

    def stop_and_vent(self) -> bool:
        """Stop the worker, clear the coil and zero the setpoints; True if the board took it."""
        with self._cond:
            self._stop = True
            self._output = _VENT
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(self._config.io_timeout_s * 8 + self._config.period_s + 1.0)
        try:
            self._valves.connect()
            self._valves.write_enable(False)
            self._valves.write_setpoints([0] * N_CHANNELS)
        except DeviceError as error:
            self._last_error = str(error)
            return False
        finally:
            self._valves.close()
        return True

    # ----- worker
    def _run(self) -> None:
        backoff = self._config.reconnect_backoff_min_s
        while True:
            with self._cond:
                if self._stop:
                    return
                connected = self._connected
            if not connected:
                if self._reconnect():
                    backoff = self._config.reconnect_backoff_min_s
                else:
                    with self._cond:
                        self._cond.wait_for(lambda: self._stop, timeout=backoff)
                    backoff = min(backoff * 2, self._config.reconnect_backoff_max_s)
                    continue
            with self._cond:
                self._cond.wait_for(lambda: self._pending or self._stop, self._config.period_s)
                if self._stop:
                    return
                output, self._pending = self._output, False
            self._cycle(output)

    def _reconnect(self) -> bool:
        try:
            self._valves.connect()
        except DeviceError as error:
            with self._cond:
                self._last_error = str(error)
            return False
        with self._cond:
            self._connected = True
            self._coil = None
            self.reconnects += 1
            output = self._output
        self._cycle(output)
        return self.connected

    def _cycle(self, output: _Output) -> None:
        """One write of ``output`` and one read back; a failure is a fault."""
        try:
            counts = self._map.kpa_to_counts(output.setpoint_kpa, self._limit_kpa)
            if not output.enabled:
                if self._coil is not False:
                    self._valves.write_enable(False)
                    self._coil = False
                self._valves.write_setpoints([0] * N_CHANNELS)
            else:
                self._valves.write_setpoints(counts)
                if self._coil is not True:
                    self._valves.write_enable(True)
                    self._coil = True
            measured = self._map.counts_to_kpa(self._valves.read_measured())
            board_enabled = self._valves.read_enable()
        except DeviceError as error:
            self._fault(str(error))
            return
        with self._cond:
            self.cycles += 1
            self._readback = Readback(measured, board_enabled, time.monotonic())
            if output.enabled and not board_enabled:
                # The board vented itself (a local e-stop): never set the coil again
                # on an output decided before the caller has handled this.
                self._board_drops += 1
                self._fault_generation += 1
                self._last_error = f"{self._config.where()}: the board cleared its enable coil"
                self._output = _VENT
                self._coil = False
            self._connected = True

    def _fault(self, message: str) -> None:
        self._valves.close()
        with self._cond:
            self._connected = False
            self._fault_generation += 1
            self._last_error = message
            self._output = _VENT
            self._pending = False
            self._coil = None
            self._readback = None
