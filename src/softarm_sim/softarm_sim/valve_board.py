"""A valve board on Modbus TCP or RTU, in-process: the device end of the register map.

``ValveBoard`` serves the register map of ``RegisterMap`` with pymodbus, on
127.0.0.1 (TCP) or on a serial port (RTU; ``NullModem`` gives a pair of
pseudo-terminals joined back to back, a serial cable on this machine), from an
asyncio loop on a background thread. Whatever drives it (the fake valve board
executable, fake_hardware, tests) reads what a client commanded with
``setpoints_kpa()`` (on the board's own full scale) and ``enabled()`` and
provides sensor readings with ``set_measured_kpa()``; ``write_history()`` is
the last ``HISTORY_WRITES`` setpoint writes, in counts. With an ``EffectorOutput`` it
also serves the end effector's digital output (a coil, or a holding register): ``effector_on()`` is
what a client wrote there, as the gripper would see it. For tests of the client's fault handling it
can answer every request with a Modbus exception (``fail_with``), answer late
(``stall``), answer read-coils with a malformed frame (``malform_coil_reply``),
stop answering without closing the connection (``mute``) or drop its enable
coil as a board's local e-stop would (``drop_enable``).
"""

from __future__ import annotations

import asyncio
import os
import select
import termios
import threading
import time
import tty
from collections.abc import Sequence

import numpy as np
from pymodbus.constants import ExcCodes
from pymodbus.framer import FramerType
from pymodbus.pdu import ModbusPDU
from pymodbus.pdu.bit_message import ReadCoilsResponse
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from softarm_common.channels import N_CHANNELS
from softarm_common.errors import ConfigError, SoftarmError
from softarm_driver.valves.link import quiet_pymodbus
from softarm_driver.valves.registers import EffectorOutput, RegisterMap

#: Function codes by the table they touch.
_READ_COILS = 1
_WRITE_COILS = (5, 15)
_READ_HOLDING = 3
_WRITE_HOLDING = (6, 16)
_READ_INPUT = 4

_START_TIMEOUT_S = 10.0
#: Setpoint writes kept by ``write_history``, the newest: 33 minutes of a bridge at
#: 50 Hz, far more than any test writes, in a ring of 16-bit registers (1.2 MB), all a
#: stand-in board in a ten-hour run holds (a tuple per write took 250 bytes).
HISTORY_WRITES = 100_000
#: Board transports.
BOARD_TRANSPORTS = ("tcp", "rtu")


class BoardError(SoftarmError):
    """The board's server could not start or stop."""


class NullModem:
    """Two pseudo-terminals joined back to back: a serial cable between two local ports.

    A board opens ``board_port``, a client ``client_port``; a relay thread copies
    bytes both ways, as ``socat pty,raw pty,raw`` would.
    """

    def __init__(self) -> None:
        self._fds: list[int] = []
        self._masters: list[int] = []
        paths = []
        for _ in range(2):
            master, slave = os.openpty()
            tty.setraw(slave)  # no echo, no line editing: bytes pass as they are
            self._fds += [master, slave]  # the slave stays open: masters never see EIO
            self._masters.append(master)
            paths.append(os.ttyname(slave))
        self.board_port, self.client_port = paths
        self._stop_r, self._stop_w = os.pipe()
        self._thread = threading.Thread(target=self._relay, name="null-modem", daemon=True)
        self._thread.start()

    def _relay(self) -> None:
        a, b = self._masters
        peer = {a: b, b: a}
        while True:
            ready, _, _ = select.select([a, b, self._stop_r], [], [])
            if self._stop_r in ready:
                return
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    continue
                if data:
                    os.write(peer[fd], data)

    def close(self) -> None:
        """Stop relaying and close both pseudo-terminals."""
        os.write(self._stop_w, b"x")
        self._thread.join(5)
        for fd in [*self._fds, self._stop_r, self._stop_w]:
            os.close(fd)

    def __enter__(self) -> NullModem:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


class ValveBoard:
    """A six-channel proportional-valve board served over Modbus TCP on loopback, or RTU."""

    def __init__(
        self,
        register_map: RegisterMap | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        transport: str = "tcp",
        serial_port: str = "",
        baudrate: int = 115200,
        effector: EffectorOutput | None = None,
    ) -> None:
        if transport not in BOARD_TRANSPORTS:
            raise ConfigError(f"transport {transport!r}: use one of {', '.join(BOARD_TRANSPORTS)}")
        if transport == "tcp" and not host.startswith("127."):
            raise ConfigError(f"ValveBoard binds loopback only, not {host!r}")
        if transport == "rtu" and not serial_port:
            raise ConfigError("ValveBoard over rtu needs serial_port (e.g. NullModem.board_port)")
        self.register_map = register_map or RegisterMap()
        if effector is not None:
            self.register_map.check_effector(effector)
        self.effector = effector
        self._effector_raw = 0
        self.host = host
        self.transport = transport
        self.serial_port = serial_port
        self.baudrate = baudrate
        self._requested_port = port
        self._port = 0
        self._lock = threading.Lock()
        self._written = threading.Condition(self._lock)
        self._setpoints = [0] * N_CHANNELS
        self._measured = [self.register_map.no_reading] * N_CHANNELS
        self._coil = False
        self._coil_off_s: float | None = None
        self._writes = 0
        self._history = np.zeros((HISTORY_WRITES, N_CHANNELS), dtype=np.uint16)
        self._fault: ExcCodes | None = None
        self._stall_s = 0.0
        self._malformed = False
        self._muted = False
        self._frozen = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: ModbusTcpServer | ModbusSerialServer | None = None
        self._thread: threading.Thread | None = None

    # ----- what the simulated hardware sees
    @property
    def port(self) -> int:
        """The TCP port served (the one picked when constructed with port 0)."""
        return self._port

    def where(self) -> str:
        """The board's address, for messages."""
        if self.transport == "tcp":
            return f"Modbus TCP on {self.host}:{self.port}"
        return f"Modbus RTU on {self.serial_port}"

    def setpoints_kpa(self) -> np.ndarray:
        """The six setpoints a client wrote, in kPa on the board's own full scale."""
        with self._lock:
            counts = list(self._setpoints)
        return self.register_map.board_kpa(counts)

    def write_history(self) -> list[tuple[int, ...]]:
        """The newest ``HISTORY_WRITES`` setpoint writes (registers after each), oldest first."""
        with self._lock:
            kept = min(self._writes, len(self._history))
            rows = np.arange(self._writes - kept, self._writes) % len(self._history)
            return [tuple(row) for row in self._history[rows].tolist()]

    def setpoint_counts(self) -> list[int]:
        """The six setpoint registers as raw counts."""
        with self._lock:
            return list(self._setpoints)

    def enabled(self) -> bool:
        """True while the enable coil is set (valves may pressurize)."""
        with self._lock:
            return self._coil

    def coil_off_s(self) -> float | None:
        """When (``time.monotonic``) a client last cleared the enable coil; None if never."""
        with self._lock:
            return self._coil_off_s

    def effector_raw(self) -> int:
        """The end effector output's value: 0 or 1 for a coil, the register's value."""
        with self._lock:
            return self._effector_raw

    def effector_on(self) -> bool:
        """True while a client holds the end effector's output on (False without one)."""
        if self.effector is None:
            return False
        return self.effector.decode(self.effector_raw()) is True

    def force_effector(self, raw: int) -> None:
        """Set the effector output from the board side (a stuck or shorted output stage)."""
        with self._lock:
            self._effector_raw = int(raw)

    def applied_kpa(self) -> np.ndarray:
        """What reaches the valves: the setpoints while enabled, zeros while vented."""
        return self.setpoints_kpa() if self.enabled() else np.zeros(N_CHANNELS)

    def set_measured_kpa(self, values: Sequence[float] | np.ndarray) -> None:
        """Set the six sensor readings clients read; NaN means "no reading"."""
        counts = self.register_map.measured_to_counts(values)
        with self._lock:
            self._measured = counts

    def wait_for_setpoints(self, counts: Sequence[int], timeout: float) -> bool:
        """Wait until a client has written exactly ``counts``; False on timeout."""
        expected = [int(c) for c in counts]
        with self._written:
            return self._written.wait_for(lambda: self._setpoints == expected, timeout)

    @property
    def write_count(self) -> int:
        """How many setpoint writes the board has served."""
        with self._lock:
            return self._writes

    # ----- fault injection for tests
    def fail_with(self, code: ExcCodes | None) -> None:
        """Answer every request with Modbus exception ``code`` (None: answer normally)."""
        with self._lock:
            self._fault = code

    def stall(self, seconds: float) -> None:
        """Delay every answer by ``seconds`` (0: answer at once)."""
        with self._lock:
            self._stall_s = float(seconds)

    def drop_enable(self) -> None:
        """Clear the enable coil from the board side, as a local e-stop button does."""
        with self._lock:
            self._coil = False

    def malform_coil_reply(self, on: bool = True) -> None:
        """Answer read-coils with byte count 0 (a malformed frame) while ``on``."""
        with self._lock:
            self._malformed = bool(on)

    def freeze_outputs(self, on: bool = True) -> None:
        """Acknowledge writes without applying them (a stuck output stage) while ``on``."""
        with self._lock:
            self._frozen = bool(on)

    def mute(self, on: bool = True) -> None:
        """Stop answering (requests are still served), without closing any connection."""
        with self._lock:
            self._muted = bool(on)

    def _trace_pdu(self, sending: bool, pdu: ModbusPDU) -> ModbusPDU:
        with self._lock:
            malformed = self._malformed
        if sending and malformed and isinstance(pdu, ReadCoilsResponse):
            pdu.bits = []
        return pdu

    def _trace_packet(self, sending: bool, packet: bytes) -> bytes:
        with self._lock:
            muted = self._muted
        return b"" if sending and muted else packet

    def power_off(self) -> None:
        """Cut the board's power: stop serving; the coil and setpoints are lost (zero)."""
        self.stop()
        with self._lock:
            self._coil = False
            self._effector_raw = 0
            self._setpoints = [0] * N_CHANNELS
            self._measured = [self.register_map.no_reading] * N_CHANNELS

    def power_on(self) -> None:
        """Power the board again: serve on the same port, vented until a client enables."""
        if self._thread is not None:
            return
        self._requested_port = self._port or self._requested_port
        self.start()

    @property
    def serving(self) -> bool:
        """True while the board answers on its port."""
        return self._thread is not None

    # ----- lifecycle
    def start(self) -> ValveBoard:
        """Start serving on a background thread; return once the port is bound."""
        if self._thread is not None:
            raise BoardError("ValveBoard already started")
        quiet_pymodbus()  # a client hanging up is routine here, not a frame dump
        ready = threading.Event()
        errors: list[BaseException] = []
        self._thread = threading.Thread(
            target=self._run, args=(ready, errors), name="valve-board", daemon=True
        )
        self._thread.start()
        if not ready.wait(_START_TIMEOUT_S) or errors:
            self.stop()
            detail = errors[0] if errors else "timed out"
            raise BoardError(f"valve board on {self.host}:{self._requested_port}: {detail}")
        return self

    def stop(self) -> None:
        """Stop serving and close every client connection."""
        loop, thread = self._loop, self._thread
        if loop is not None and loop.is_running() and self._server is not None:
            asyncio.run_coroutine_threadsafe(self._server.shutdown(), loop).result(5)
        if thread is not None:
            thread.join(5)
        self._thread = None
        self._loop = None
        self._server = None

    def __enter__(self) -> ValveBoard:
        return self.start()

    def __exit__(self, *_exc: object) -> None:
        self.stop()

    def _run(self, ready: threading.Event, errors: list[BaseException]) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._serve(ready))
        except Exception as error:  # reported to start(), which raises BoardError
            errors.append(error)
            ready.set()
        finally:
            loop.close()

    async def _serve(self, ready: threading.Event) -> None:
        m = self.register_map
        coils = [SimData(m.enable_coil, values=[False], datatype=DataType.BITS)]
        holding = [SimData(m.setpoint_address, count=N_CHANNELS, datatype=DataType.REGISTERS)]
        effector = self.effector
        if effector is not None and effector.target == "coil":
            if effector.address // 16 != m.enable_coil // 16:  # a coil block is 16 coils
                coils.append(SimData(effector.address, values=[False], datatype=DataType.BITS))
                coils.sort(key=lambda block: block.address)
        elif effector is not None:
            holding.append(SimData(effector.address, count=1, datatype=DataType.REGISTERS))
            holding.sort(key=lambda block: block.address)
        device = SimDevice(
            id=m.unit_id,
            simdata=(
                coils,
                [SimData(0, values=[False], datatype=DataType.BITS)],
                holding,
                [SimData(m.measured_address, count=N_CHANNELS, datatype=DataType.REGISTERS)],
            ),
            action=self._action,
        )
        traces = {"trace_pdu": self._trace_pdu, "trace_packet": self._trace_packet}
        if self.transport == "tcp":
            self._server = ModbusTcpServer(
                device, address=(self.host, self._requested_port), **traces
            )
        else:
            _flush_input(self.serial_port)  # requests sent while no board listened
            self._server = ModbusSerialServer(
                device,
                framer=FramerType.RTU,
                port=self.serial_port,
                baudrate=self.baudrate,
                **traces,
            )
        await self._server.serve_forever(background=True)
        if self.transport == "tcp":
            self._port = self._server.transport.sockets[0].getsockname()[1]
        ready.set()
        await self._server.serving

    async def _action(  # noqa: PLR0917 (pymodbus calls it positionally)
        self,
        function_code: int,
        start_address: int,
        address: int,
        count: int,
        registers: list[int],
        set_values: list[int] | list[bool] | None,
    ) -> ExcCodes | None:
        """Keep the board's state and the served registers in step, on every request."""
        with self._lock:
            fault, stall, frozen = self._fault, self._stall_s, self._frozen
        if stall > 0:
            await asyncio.sleep(stall)
        if fault is not None:
            return fault
        m = self.register_map
        effector = self.effector
        coil_effector = effector is not None and effector.target == "coil"
        register_effector = effector is not None and effector.target == "register"
        with self._lock:
            if frozen and function_code in (*_WRITE_HOLDING, *_WRITE_COILS):
                pass  # acknowledged, not applied: reads (served from the state) show it
            elif (
                register_effector
                and function_code in _WRITE_HOLDING
                and set_values is not None
                and address <= effector.address < address + len(set_values)
            ):
                self._effector_raw = int(set_values[effector.address - address])
            elif (
                register_effector
                and function_code == _READ_HOLDING
                and (address <= effector.address < address + count)
            ):
                registers[effector.address - start_address] = self._effector_raw
            elif function_code in _WRITE_HOLDING and set_values is not None:
                first = address - m.setpoint_address
                for i, value in enumerate(set_values):
                    self._setpoints[first + i] = int(value)
                self._history[self._writes % len(self._history)] = self._setpoints
                self._writes += 1
                self._written.notify_all()
            elif function_code == _READ_HOLDING:
                offset = m.setpoint_address - start_address
                registers[offset : offset + N_CHANNELS] = self._setpoints
            elif function_code == _READ_INPUT:
                offset = m.measured_address - start_address
                registers[offset : offset + N_CHANNELS] = self._measured
            elif function_code in _WRITE_COILS and set_values is not None:
                if address <= m.enable_coil < address + len(set_values):
                    coil = bool(set_values[m.enable_coil - address])
                    if self._coil and not coil:
                        self._coil_off_s = time.monotonic()
                    self._coil = coil
                if coil_effector and address <= effector.address < address + len(set_values):
                    self._effector_raw = int(bool(set_values[effector.address - address]))
            elif function_code == _READ_COILS:
                _serve_coil(registers, start_address, m.enable_coil, self._coil)
                if coil_effector:
                    _serve_coil(registers, start_address, effector.address, self._effector_raw)
        return None


def _serve_coil(registers: list[int], start_address: int, coil: int, on: bool | int) -> None:
    """Put ``coil``'s state into the served coil block (16 coils per register)."""
    index = coil // 16 - start_address
    bit = 1 << (coil % 16)
    registers[index] = registers[index] | bit if on else registers[index] & ~bit


def _flush_input(path: str) -> None:
    """Discard what waits unread on serial port ``path``."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    try:
        termios.tcflush(fd, termios.TCIFLUSH)
    finally:
        os.close(fd)
