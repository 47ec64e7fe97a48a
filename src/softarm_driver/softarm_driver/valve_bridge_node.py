"""valve_bridge: ``pressure_command`` in, six proportional valves over Modbus out.

A thin node around ``softarm_driver.valves``: the safety state machine decides
what may be applied (on the node's clock, so simulated time works), a
worker-thread link writes it to the board and reads the sensors back, and the
node publishes ``valve_state`` at ``rate_hz`` and ``/diagnostics`` once a
second (on the steady clock, so health shows even while simulated time is
held). Services: ``enable`` (std_srvs/SetBool) and ``vent`` (std_srvs/Trigger).
On shutdown the valves are vented (coil off, setpoints zero) before the process
exits.
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from std_srvs.srv import SetBool, Trigger

from softarm_common.channels import N_CHANNELS
from softarm_common.ros import COMMAND_QOS, STATE_QOS, Diagnostics, declare, run_node
from softarm_driver.valve_params import declare_register_map, declare_safety_config
from softarm_driver.valves.link import TRANSPORTS, LinkConfig, ModbusValves, ValveLink
from softarm_driver.valves.safety import SafetyMachine, Status
from softarm_msgs.msg import PressureCommand, ValveState

#: How old a sensor reading may be before valve_state reports NaN, in periods.
_STALE_PERIODS = 5
_DIAGNOSTICS_PERIOD_S = 1.0
_FINAL_STATE_WAIT_S = 1.0
#: Diagnostic level per status, as the integers ``Diagnostics.publish`` takes
#: (the message's constants are bytes).
_LEVELS = {
    Status.OK: ord(DiagnosticStatus.OK),
    Status.VENTED_COMMAND: ord(DiagnosticStatus.OK),
    Status.VENTED_WATCHDOG: ord(DiagnosticStatus.WARN),
    Status.DEVICE_ERROR: ord(DiagnosticStatus.ERROR),
    Status.ESTOP: ord(DiagnosticStatus.ERROR),
}


class ValveBridge(Node):
    """The safe six-channel valve bridge."""

    def __init__(self) -> None:
        super().__init__("valve_bridge")
        link = LinkConfig(
            transport=declare(
                self, "transport", "tcp", "Modbus transport to the board", choices=TRANSPORTS
            ),
            host=declare(self, "host", "127.0.0.1", "Board address (transport tcp)"),
            port=declare(self, "port", 502, "Board TCP port (transport tcp)", lo=1, hi=65535),
            serial_port=declare(
                self, "serial_port", "/dev/ttyUSB0", "Serial device (transport rtu)"
            ),
            baudrate=declare(
                self, "baudrate", 115200, "Serial baud rate (transport rtu)", lo=1200, hi=4000000
            ),
            io_timeout_s=declare(
                self,
                "io_timeout_s",
                0.1,
                "Connect and per-request answer timeout, s",
                lo=0.005,
                hi=10.0,
            ),
            reconnect_backoff_min_s=declare(
                self,
                "reconnect_backoff_min_s",
                0.1,
                "First wait before reconnecting, s",
                lo=0.01,
                hi=60.0,
            ),
            reconnect_backoff_max_s=declare(
                self,
                "reconnect_backoff_max_s",
                5.0,
                "Longest wait between reconnections, s",
                lo=0.01,
                hi=600.0,
            ),
            period_s=1.0
            / declare(
                self,
                "rate_hz",
                20.0,
                "Board write/read and valve_state rate, Hz",
                lo=1.0,
                hi=500.0,
            ),
        )
        registers = declare_register_map(self)
        safety = declare_safety_config(self)
        start_enabled = declare(
            self, "start_enabled", False, "Enable at start (on hardware a person enables)"
        )
        self._period_s = link.period_s
        self._safety = SafetyMachine(safety, enabled=False)
        self._link = ValveLink(ModbusValves(link, registers), safety.max_pressure_kpa).start()
        self._seen_faults = 0
        self._seen_drops = 0
        self._where = link.where()
        self._state_pub = self.create_publisher(ValveState, "valve_state", STATE_QOS)
        self._diagnostics = Diagnostics(self, hardware_id=self._where)
        self.create_subscription(
            PressureCommand, "pressure_command", self._on_command, COMMAND_QOS
        )
        self.create_service(SetBool, "enable", self._on_enable)
        self.create_service(Trigger, "vent", self._on_vent)
        self.create_timer(self._period_s, self._on_tick)
        self.create_timer(
            _DIAGNOSTICS_PERIOD_S,
            self._on_diagnostics,
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )
        # Enabled at the first connection, not before: nothing is decided blind.
        self._enable_on_connect = start_enabled
        self._output = self._safety.step(self._now())
        self.get_logger().info(
            f"valve bridge to {self._where}, unit {registers.unit_id}, max "
            f"{safety.max_pressure_kpa} kPa, slew {safety.slew_rate_kpa_per_s} kPa/s, "
            f"watchdog {safety.command_timeout_s} s, "
            f"{'enabled once connected' if start_enabled else 'disabled until enable'}"
        )

    # ----- callbacks
    def _on_command(self, msg: PressureCommand) -> None:
        now = self._now()
        if not self._safety.command(list(msg.pressure_kpa), now, msg.header.frame_id):
            self.get_logger().warning(
                f"rejected pressure_command: {self._safety.last_rejection} "
                f"(rejected so far: {dict(self._safety.rejected)})",
                throttle_duration_sec=1.0,
            )
            return
        self._apply(now)

    def _on_tick(self) -> None:
        self._apply(self._now())
        self._publish_state()

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        now = self._now()
        if request.data:
            self._handle_link_events()
            if not self._link.connected:
                response.success = False
                response.message = f"not enabled: board not connected ({self._link.last_error})"
                return response
            self._safety.enable(now)
            response.message = "enabled: valves follow the next command"
        else:
            self._safety.disable("disabled on request")
            response.message = "disabled: vented"
        response.success = True
        self.get_logger().info(response.message)
        self._apply(now)
        return response

    def _on_vent(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._safety.vent("vented on request")
        self._apply(self._now())
        response.success = True
        response.message = "vented: valves follow the next command"
        self.get_logger().info(response.message)
        return response

    def _on_diagnostics(self) -> None:
        output = self._output
        values: dict[str, object] = {
            "status": output.status.name,
            "enabled": output.enabled,
            "connected": self._link.connected,
            "link_cycles": self._link.cycles,
            "reconnects": self._link.reconnects,
            "last_error": self._link.last_error,
            "last_rejection": self._safety.last_rejection,
        }
        values.update(self._safety.counters())
        self._diagnostics.publish(_LEVELS[output.status], output.detail, values)

    # ----- internals
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _handle_link_events(self) -> None:
        """Turn what the link saw since the last look into safety events."""
        generation, drops = self._link.fault_generation, self._link.board_drops
        connected = self._link.connected
        if drops != self._seen_drops:
            self._safety.estop(f"board cleared its enable coil ({self._where})")
            self.get_logger().error("ESTOP: the board cleared its enable coil; vented")
        elif generation != self._seen_faults:
            self._safety.device_fault(self._link.last_error)
            self.get_logger().error(f"DEVICE_ERROR: {self._link.last_error}; vented")
        elif self._safety.enabled and not connected:
            self._safety.device_fault(f"board not connected: {self._link.last_error}")
            self.get_logger().error(f"DEVICE_ERROR: {self._where} not connected; vented")
        self._seen_faults, self._seen_drops = generation, drops
        if connected and self._enable_on_connect:
            self._enable_on_connect = False
            self._safety.enable(self._now())

    def _apply(self, now: float) -> None:
        self._handle_link_events()
        self._output = self._safety.step(now)
        if not self._link.submit(
            self._output.setpoint_kpa, self._output.enabled, self._seen_faults
        ):
            # A fault arrived while deciding: handle it and submit the vent.
            self._handle_link_events()
            self._output = self._safety.step(now)
            self._link.submit(self._output.setpoint_kpa, self._output.enabled, self._seen_faults)

    def _publish_state(self) -> None:
        output = self._output
        readback = self._link.readback()
        fresh = (
            readback is not None
            and time.monotonic() - readback.monotonic_s < _STALE_PERIODS * self._period_s
        )
        msg = ValveState()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = "softarm_base"
        msg.commanded_kpa = output.setpoint_kpa.tolist()
        msg.measured_kpa = (
            readback.measured_kpa.tolist() if fresh and readback else [float("nan")] * N_CHANNELS
        )
        msg.enabled = output.enabled
        msg.status = int(output.status)
        msg.detail = output.detail
        self._state_pub.publish(msg)

    def close(self) -> None:
        """Vent (coil off, setpoints zero) and say so, while ROS still works."""
        self._safety.disable("vented on shutdown")
        vented = self._link.stop_and_vent()
        self._output = self._safety.step(self._now())
        self._publish_state()
        # Reliable subscribers get the final state before the node goes.
        self._state_pub.wait_for_all_acked(Duration(seconds=_FINAL_STATE_WAIT_S))
        if vented:
            self.get_logger().info("vented on shutdown: coil off, setpoints zero")
        else:
            self.get_logger().error(
                f"could not vent on shutdown ({self._link.last_error}): check the board"
            )


def main(args: list[str] | None = None) -> int:
    """Run the valve bridge until SIGINT or SIGTERM."""
    return run_node(ValveBridge, args)


if __name__ == "__main__":
    raise SystemExit(main())
