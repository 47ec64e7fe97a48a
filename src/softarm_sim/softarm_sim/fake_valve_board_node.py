"""fake_valve_board: the simulated arm behind a Modbus TCP valve board on 127.0.0.1.

Serves the valve board's register map (``softarm_sim.valve_board``) and
steps a ``SimulatedArm`` in real time (times ``real_time_factor``): what a
client writes to the setpoint registers, while the enable coil is set, is what
the arm's valves get; the arm's pressure sensors fill the input registers.
For tests, benchmarks and the demo: ``valve_bridge`` runs against it unchanged.
"""

from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from softarm_common.ros import declare, run_node
from softarm_driver.valve_params import declare_register_map
from softarm_sim import SimulatedArm, SimulatorConfig
from softarm_sim.valve_board import ValveBoard

#: Longest arm-time step taken at once (after a stall, the arm catches up no faster).
_MAX_STEP_S = 0.1


class FakeValveBoard(Node):
    """A ValveBoard fed by the simulated arm."""

    def __init__(self) -> None:
        super().__init__("fake_valve_board")
        port = declare(
            self, "port", 1502, "TCP port on 127.0.0.1 (0: any free port)", lo=0, hi=65535
        )
        registers = declare_register_map(self)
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
        self._board = ValveBoard(registers, port=port).start()
        self._last = time.monotonic()
        self._board.set_measured_kpa(self._arm.measured_kpa[0])
        self.create_timer(step_s, self._on_step, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"serving Modbus TCP on {self._board.host}:{self._board.port} "
            f"(unit {registers.unit_id}), simulated arm seed {seed}"
        )

    def _on_step(self) -> None:
        now = time.monotonic()
        dt = min(now - self._last, _MAX_STEP_S) * self._rtf
        self._last = now
        if dt <= 0:
            return
        self._arm.step(self._board.applied_kpa(), dt)
        self._board.set_measured_kpa(self._arm.measured_kpa[0])

    def close(self) -> None:
        """Stop serving (clients see the connection drop)."""
        self._board.stop()


def main(args: list[str] | None = None) -> int:
    """Run the fake valve board until SIGINT or SIGTERM."""
    return run_node(FakeValveBoard, args)


if __name__ == "__main__":
    raise SystemExit(main())
