"""fake_valve_board: the simulated arm behind a Modbus valve board (TCP on 127.0.0.1, or RTU).

Serves the valve board's register map (``softarm_sim.valve_board``), with the
same register-map and full-scale parameters as ``valve_bridge``, and steps a
``SimulatedArm`` in real time (times ``real_time_factor``): what a client
writes to the setpoint registers, while the enable coil is set, is what the
arm's valves get; the arm's pressure sensors fill the input registers. With
``effector_kind`` other than none it serves the end effector's output (the same
``effector_*`` parameters as ``valve_bridge``). With
``transport:=rtu`` and no ``serial_port`` it opens a ``NullModem`` and logs the
port a client opens. For tests, benchmarks and the demo: ``valve_bridge`` runs
against it unchanged. ``inject_fault`` (settable at run time) makes it
misbehave as a broken board would: ``malformed_coil_reply``, ``mute`` (no
answers, connection open), ``overpressure_kpa:<kPa>`` (every sensor reads that),
or ``none``.
"""

from __future__ import annotations

import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from softarm_common.channels import N_CHANNELS
from softarm_common.ros import declare, run_node
from softarm_driver.valve_params import declare_effector_config, declare_register_map
from softarm_sim import SimulatedArm, SimulatorConfig
from softarm_sim.valve_board import BOARD_TRANSPORTS, NullModem, ValveBoard

#: Longest arm-time step taken at once (after a stall, the arm catches up no faster).
_MAX_STEP_S = 0.1


class FakeValveBoard(Node):
    """A ValveBoard fed by the simulated arm."""

    def __init__(self) -> None:
        super().__init__("fake_valve_board")
        port = declare(
            self, "port", 1502, "TCP port on 127.0.0.1 (0: any free port)", lo=0, hi=65535
        )
        transport = declare(
            self, "transport", "tcp", "Modbus transport served", choices=BOARD_TRANSPORTS
        )
        serial_port = declare(
            self, "serial_port", "", "rtu: serial port to serve ('': a new null modem's end)"
        )
        baudrate = declare(self, "baudrate", 115200, "rtu: baud rate", lo=1200, hi=4000000)
        declare(
            self,
            "inject_fault",
            "none",
            "Misbehave for tests: none, malformed_coil_reply, mute, overpressure_kpa:<kPa>",
            read_only=False,
        )
        registers = declare_register_map(self)
        effector = declare_effector_config(self)
        arm_file = declare(
            self,
            "arm",
            "",
            "Simulator file, or an arm description played with the packaged mechanics "
            "('' = the packaged sim_arm.yaml)",
        )
        seed = declare(self, "seed", 0, "Seed of the simulated arm", lo=0, hi=2**31 - 1)
        step_s = declare(
            self, "step_s", 0.01, "Wall-clock period of arm steps, s", lo=0.001, hi=1.0
        )
        self._rtf = declare(
            self, "real_time_factor", 1.0, "Arm seconds per wall second", lo=0.01, hi=100.0
        )
        self._arm = SimulatedArm(SimulatorConfig.load(arm_file), seed=seed)
        self._modem: NullModem | None = None
        client_port = serial_port
        if transport == "rtu" and not serial_port:
            self._modem = NullModem()
            serial_port, client_port = self._modem.board_port, self._modem.client_port
        self._overpressure_kpa: float | None = None
        self._board = ValveBoard(
            registers,
            port=port,
            transport=transport,
            serial_port=serial_port,
            baudrate=baudrate,
            effector=effector.output if effector.present else None,
        ).start()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._on_set_parameters([self.get_parameter("inject_fault")])
        self._last = time.monotonic()
        self._board.set_measured_kpa(self._arm.measured_kpa[0])
        self.create_timer(step_s, self._on_step, clock=Clock(clock_type=ClockType.STEADY_TIME))
        where = (
            f"Modbus TCP on {self._board.host}:{self._board.port}"
            if transport == "tcp"
            else f"Modbus RTU on {serial_port} (clients open {client_port})"
        )
        self.get_logger().info(
            f"serving {where} (unit {registers.unit_id}, full scale "
            f"{registers.full_scale_counts} counts = {registers.full_scale_kpa} kPa), "
            f"simulated arm seed {seed}"
        )

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name != "inject_fault":
                continue
            fault = str(parameter.value)
            kind, _, value = fault.partition(":")
            if kind not in ("none", "malformed_coil_reply", "mute", "overpressure_kpa"):
                return SetParametersResult(successful=False, reason=f"unknown fault {fault!r}")
            try:
                overpressure = float(value) if kind == "overpressure_kpa" else None
            except ValueError:
                return SetParametersResult(
                    successful=False, reason=f"{fault!r}: expected overpressure_kpa:<kPa>"
                )
            self._board.malform_coil_reply(kind == "malformed_coil_reply")
            self._board.mute(kind == "mute")
            self._overpressure_kpa = overpressure
            self.get_logger().warning(f"injected fault: {fault}")
        return SetParametersResult(successful=True)

    def _on_step(self) -> None:
        now = time.monotonic()
        dt = min(now - self._last, _MAX_STEP_S) * self._rtf
        self._last = now
        if dt <= 0:
            return
        self._arm.step(self._board.applied_kpa(), dt)
        if self._overpressure_kpa is not None:
            self._board.set_measured_kpa([self._overpressure_kpa] * N_CHANNELS)
        else:
            self._board.set_measured_kpa(self._arm.measured_kpa[0])

    def close(self) -> None:
        """Stop serving (clients see the connection drop)."""
        self._board.stop()
        if self._modem is not None:
            self._modem.close()


def main(args: list[str] | None = None) -> int:
    """Run the fake valve board until SIGINT or SIGTERM."""
    return run_node(FakeValveBoard, args)


if __name__ == "__main__":
    raise SystemExit(main())
