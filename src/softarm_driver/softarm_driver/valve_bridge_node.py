"""valve_bridge: ``pressure_command`` in, six proportional valves over Modbus out.

A thin node around ``softarm_driver.valves``: ``BridgeCore`` decides what may be
applied (the safety state machine on a steady clock, plus the node's clock
under ``use_sim_time``; command stamps; link liveness; the board's readings),
a worker-thread link writes it to the board and reads the sensors back, and
the node publishes ``valve_state`` at ``rate_hz`` and ``/diagnostics`` once a
second, both on the steady clock, so health shows even while simulated time
is held. Services: ``enable`` (std_srvs/SetBool), ``vent`` (std_srvs/Trigger,
latched until ``enable``) and ``effector`` (std_srvs/SetBool: grip or release the
end effector on the board's digital output; its state on ``effector_state`` at
``rate_hz`` when there is one). ``use_sim_time`` cannot change while the bridge
runs. On shutdown the valves are vented (coil off, setpoints zero, read back)
before the process exits. The rules, faults and what the operator sees are in
docs/valves-safety.md.
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import SetBool, Trigger

from softarm_common.cdr import ValveStateWriter
from softarm_common.channels import N_CHANNELS
from softarm_common.ros import (
    COMMAND_QOS,
    STATE_QOS,
    Diagnostics,
    declare,
    node_log,
    run_node,
    to_stamp,
    wait_delivered,
)
from softarm_driver.valve_params import (
    declare_bridge_config,
    declare_effector_config,
    declare_register_map,
    declare_safety_config,
)
from softarm_driver.valves.bridge import BridgeCore
from softarm_driver.valves.effector import EffectorStatus
from softarm_driver.valves.link import TRANSPORTS, LinkConfig, ModbusValves, ValveLink
from softarm_driver.valves.safety import SafetyMachine, Status
from softarm_msgs.msg import EffectorState, PressureCommand, ValveState

_DIAGNOSTICS_PERIOD_S = 1.0
#: ``measured_kpa`` before the board has been read: no reading, NaN.
_NO_READING = [float("nan")] * N_CHANNELS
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
        effector = declare_effector_config(self)
        safety = declare_safety_config(self)
        self._simulated = bool(self.get_parameter("use_sim_time").value)
        bridge = declare_bridge_config(self, simulated=self._simulated)
        start_enabled = declare(
            self, "start_enabled", False, "Enable at start (on hardware a person enables)"
        )
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._period_s = link.period_s
        self._where = link.where()
        valves = ModbusValves(link, registers)
        self._link = ValveLink(valves, safety.max_pressure_kpa, effector, watch_caller=True)
        self._core = BridgeCore(
            SafetyMachine(safety, enabled=False),
            self._link,
            bridge,
            where=self._where,
            node_clock_s=self._now,
            log=node_log(self),
            # Enabled at the first connection (and clock), not before: nothing is decided blind.
            start_enabled=start_enabled,
            effector=effector,
        )
        self._state_pub = self.create_publisher(ValveState, "valve_state", STATE_QOS)
        self._state_msg = ValveStateWriter("softarm_base")
        self._effector_pub = self.create_publisher(EffectorState, "effector_state", STATE_QOS)
        self._diagnostics = Diagnostics(self, hardware_id=self._where)
        self.create_subscription(
            PressureCommand, "pressure_command", self._on_command, COMMAND_QOS
        )
        self.create_service(SetBool, "enable", self._on_enable)
        self.create_service(Trigger, "vent", self._on_vent)
        self.create_service(SetBool, "effector", self._on_effector)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # Both on the steady clock: a held or absent simulated clock cannot stop the watchdog.
        self.create_timer(self._period_s, self._on_tick, clock=steady)
        self.create_timer(_DIAGNOSTICS_PERIOD_S, self._on_diagnostics, clock=steady)
        self._summary = (
            f"valve bridge to {self._where}, unit {registers.unit_id}, max "
            f"{safety.max_pressure_kpa} kPa, board full scale {registers.full_scale_counts} "
            f"counts = {registers.full_scale_kpa} kPa ({registers.register_bits}-bit), slew "
            f"{safety.slew_rate_kpa_per_s} kPa/s, watchdog {safety.command_timeout_s} s "
            f"({'steady and simulated clocks' if self._simulated else 'steady clock'}), "
            f"commands at most {bridge.max_command_age_s} s old, "
            f"{'enabled once connected' if start_enabled else 'disabled until enable'}; "
            f"{effector.describe()}"
        )

    def start(self) -> None:
        """Connect to the board (``run_node``, parameters passed): the link thread runs."""
        self._link.start()
        self.get_logger().info(self._summary)

    # ----- callbacks
    def _on_command(self, msg: PressureCommand) -> None:
        stamp_s = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        # The message's own float64 array: the safety machine copies what it keeps.
        if not self._core.command(msg.pressure_kpa, stamp_s, msg.header.frame_id):
            self.get_logger().warning(
                f"rejected pressure_command: {self._core.safety.last_rejection} "
                f"(rejected so far: {dict(self._core.safety.rejected)})",
                throttle_duration_sec=1.0,
            )

    def _on_tick(self) -> None:
        self._core.tick()
        self._publish_state()

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if request.data:
            response.success, response.message = self._core.enable()
        else:
            response.success, response.message = True, self._core.disable()
        if not response.success:
            self.get_logger().warning(response.message)
        self._publish_state()
        return response

    def _on_vent(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.message = self._core.vent()
        response.success = True
        self._publish_state()
        return response

    def _on_effector(
        self, request: SetBool.Request, response: SetBool.Response
    ) -> SetBool.Response:
        response.success, response.message = self._core.grip(request.data)
        self._publish_state()
        return response

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == "use_sim_time" and bool(parameter.value) != self._simulated:
                return SetParametersResult(
                    successful=False,
                    reason=(
                        "use_sim_time cannot change under a running valve bridge (the "
                        "watchdog's clock would change mid-run): restart the bridge with it"
                    ),
                )
        return SetParametersResult(successful=True)

    def _on_diagnostics(self) -> None:
        core = self._core
        output = core.output
        values: dict[str, object] = {
            "status": output.status.name,
            "enabled": output.enabled,
            "connected": self._link.connected,
            "link_cycles": self._link.cycles,
            "reconnects": self._link.reconnects,
            "last_error": self._link.last_error,
            "last_rejection": core.safety.last_rejection,
        }
        values.update(core.counters())
        values.update(core.safety.counters())
        effector = core.effector_status()
        values["effector_output_on"] = _on_off(effector.output_on)
        values["effector_detail"] = effector.detail
        self._diagnostics.publish(_LEVELS[output.status], core.detail(), values)

    # ----- internals
    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _publish_state(self) -> None:
        output = self._core.output
        readback = self._core.fresh_readback()
        stamp_ns = self.get_clock().now().nanoseconds
        self._state_pub.publish(
            self._state_msg.of(
                stamp_ns,
                output.setpoint_kpa.tolist(),
                readback.measured_kpa.tolist() if readback else _NO_READING,
                enabled=output.enabled,
                status=int(output.status),
                detail=self._core.detail(),
            )
        )
        effector = self._core.effector_status()
        # Without an effector (kind none) no stream, as the fake hardware: a bag would
        # hold one "none" state per valve state.
        if effector.kind != "none":
            self._effector_pub.publish(effector_msg(effector, to_stamp(stamp_ns)))

    def close(self) -> None:
        """Vent (coil off, setpoints zero, read back) and say so, while ROS still works."""
        vented = self._core.shutdown()
        self._publish_state()
        wait_delivered([self._state_pub, self._effector_pub])
        if vented:
            self.get_logger().warning("vented on shutdown: coil off, setpoints zero (read back)")
        else:
            self.get_logger().error(
                f"could not vent on shutdown ({self._link.last_error}): check the board"
            )


def effector_msg(status: EffectorStatus, stamp: object) -> EffectorState:
    """``status`` as an ``EffectorState`` message stamped ``stamp`` (output unread: off)."""
    msg = EffectorState()
    msg.header.stamp = stamp
    msg.header.frame_id = "softarm_base"
    msg.kind = status.kind
    msg.commanded_on = status.commanded_on
    msg.output_on = bool(status.output_on)
    msg.fault_rule = status.fault_rule
    msg.detail = status.detail
    return msg


def _on_off(value: bool | None) -> str:
    return "unknown" if value is None else ("on" if value else "off")


def main(args: list[str] | None = None) -> int:
    """Run the valve bridge until SIGINT or SIGTERM.

    Under rclpy's C++ ``EventsExecutor`` by default: it hands a command to the callback
    sooner than the single-threaded executor and, once the callback returns, releases the
    interpreter to the link thread at once instead of rebuilding a wait set first
    (bench/bench_valve_bridge.py; docs/results/benchmarks.md). No callback here takes
    the message info, which rclpy 7.1's ``EventsExecutor`` cannot give.
    """
    return run_node(ValveBridge, args, executor="events")


if __name__ == "__main__":
    raise SystemExit(main())
