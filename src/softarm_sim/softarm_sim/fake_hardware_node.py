"""fake_hardware: the simulated arm standing in for valves, arm and mocap, on a simulated clock.

A thin node around ``softarm_sim.hardware.HardwareSim``. It owns ``/clock``.

``interface:=topics`` talks ROS directly: it subscribes ``pressure_command``,
publishes ``valve_state``, ``tip_pose`` and the base body's world pose on
``bodies/<base_tracker>`` (only valid mocap samples: a dropout publishes nothing;
``base_tilt_deg``, settable while running, tilts the base about its own x axis, as a
wearer lowering the forearm would) and offers ``enable``, ``vent`` and ``effector``
with the valve bridge's rules, and publishes ``effector_state`` with each
``valve_state`` when an effector is configured (``effector_kind`` not ``none``). With
``lockstep:=true`` every ``pressure_command`` (valid or not: a rejected one keeps
the last valid command) covers exactly ``lockstep_period_s``
of simulated time, simulated at once; the clock then holds until the next
command, so the same seed gives the same data however loaded the machine is.
With ``lockstep:=false`` the clock runs at ``real_time_factor``.

``interface:=devices`` serves the hardware's own protocols on 127.0.0.1 instead: a
Modbus TCP valve board (``softarm_sim.valve_board``) that ``valve_bridge`` drives,
and a VRPN server (``softarm_mocap.vrpn``) streaming the base and tip bodies in the
mocap ``world`` frame for the mocap node (in the units and with the up axis a
``mocap_node`` with ``position_scale:=vrpn_position_scale`` and
``up_axis:=vrpn_up_axis`` reads back), stamped with simulated time (as XINGYING
stamps with its own clock); the clock runs at ``real_time_factor``. For fault
injection it offers ``~/board_power`` (std_srvs/SetBool: false cuts the board's power,
true restores it on the same port) and ``~/mocap_dropout`` (true: VRPN streams nothing).

The arm simulated is ``arm`` (a simulator file, or an arm description played with
the packaged mechanics) with ``seed``: one simulated arm instance.

With ``object_present`` an object waits at ``object_position_m`` for the end effector
(``softarm_sim.payload``); its true pose goes out with each mocap sample: on
``object_pose`` (``softarm_base``) with the topics interface, as the VRPN body
``object_tracker`` (so ``mocap_node`` publishes ``bodies/object``) with devices.

The two are ``TopicsInterface`` (here) and ``softarm_sim.interfaces.DevicesInterface``,
one interface chosen at start; the diagnostics are ``softarm_sim.interfaces``'s.
"""

from __future__ import annotations

import math
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import SetBool, Trigger

from softarm_common.arm import arm_label
from softarm_common.cdr import PoseWriter, ValveStateWriter, clock_bytes
from softarm_common.errors import ConfigError
from softarm_common.geometry import quat_from_rotation_vector, quat_multiply
from softarm_common.ros import (
    COMMAND_QOS,
    POSE_QOS,
    STATE_QOS,
    Diagnostics,
    declare,
    node_log,
    run_node,
    to_stamp,
    wait_delivered,
)
from softarm_driver.valve_bridge_node import effector_msg
from softarm_driver.valve_params import (
    declare_effector_config,
    declare_register_map,
    declare_safety_config,
)
from softarm_driver.valves.effector import EffectorRules
from softarm_driver.valves.safety import SafetyMachine
from softarm_mocap.bodies import DEFAULT_BASE_BODY, DEFAULT_TIP_BODY, topic_token
from softarm_msgs.msg import EffectorState, PressureCommand, ValveState
from softarm_sim import SimulatedArm, SimulatorConfig
from softarm_sim.hardware import (
    NS_PER_S,
    ClockTick,
    Event,
    HardwareSim,
    ObjectPose,
    PoseSample,
    ValveSample,
)
from softarm_sim.interfaces import (
    DevicesInterface,
    HardwareInterface,
    InterfaceReport,
    hardware_health,
    safety_report,
)
from softarm_sim.payload import REST_RULES, ObjectConfig, SimObject

#: Wall period of the free-running clock's updates, s.
_FREE_RUN_TICK_S = 0.02
#: While the lock-step clock holds, it is published again this often (wall s), so a
#: command source that starts later still learns the time.
_HOLD_REPUBLISH_S = 1.0
_DIAGNOSTICS_PERIOD_S = 1.0
_FRAME = "softarm_base"


class FakeHardware(Node):
    """Simulated valves, arm and mocap behind ROS topics or real device protocols."""

    def __init__(self) -> None:
        super().__init__("fake_hardware")
        interface = declare(
            self,
            "interface",
            "topics",
            "topics: ROS topics and services; devices: Modbus board and VRPN server",
            choices=("topics", "devices"),
        )
        lockstep = declare(
            self,
            "lockstep",
            True,
            "topics interface: each pressure_command covers one lockstep_period_s of sim time",
        )
        topics = interface == "topics"
        self._lockstep = lockstep and topics
        period_s = declare(
            self,
            "lockstep_period_s",
            3.0,
            "Simulated time one command covers in lock-step, s",
            lo=0.01,
            hi=3600.0,
        )
        start_time_s = declare(
            self, "start_time_s", 1.0, "Simulated time at start, s", lo=0.0, hi=1.0e9
        )
        clock_step_s = declare(
            self,
            "clock_step_s",
            0.5,
            "Sim-time interval between /clock messages, s (free-running: also every update)",
            lo=0.001,
            hi=60.0,
        )
        state_rate_hz = declare(
            self, "state_rate_hz", 2.0, "valve_state rate in sim time, Hz", lo=0.01, hi=1000.0
        )
        pose_rate_hz = declare(
            self, "pose_rate_hz", 2.0, "tip_pose (mocap) rate in sim time, Hz", lo=0.01, hi=1000.0
        )
        self._rtf = declare(
            self,
            "real_time_factor",
            1.0,
            "Free-running clock: sim seconds per wall second",
            lo=0.01,
            hi=1000.0,
        )
        seed = declare(
            self,
            "seed",
            0,
            "Which simulated arm: seed of its actuator gains and its noise (part of its identity)",
            lo=0,
            hi=2**31 - 1,
        )
        arm_file = declare(
            self,
            "arm",
            "",
            "Simulator file, or an arm description played with the packaged mechanics "
            "(bringup passes its top-level arm); '' = the packaged sim_arm.yaml",
        )
        # The valve bridge's own parameters (names, defaults, ranges), and its rules.
        safety = declare_safety_config(self)
        registers = declare_register_map(self)
        effector = declare_effector_config(self)
        registers.check_effector(effector.output)
        payload = self._declare_object()
        start_enabled = declare(
            self, "start_enabled", True, "Valves enabled at start (a simulation needs no person)"
        )
        pose_reliable = declare(
            self,
            "pose_reliable",
            False,
            "tip_pose QoS reliable (campaigns: nothing lost) instead of sensor data",
        )
        modbus_port = declare(
            self,
            "modbus_port",
            0,
            "devices: Modbus TCP port (0 = pick a free one)",
            lo=0,
            hi=65535,
        )
        vrpn_port = declare(
            self, "vrpn_port", 0, "devices: VRPN TCP port (0 = pick a free one)", lo=0, hi=65535
        )
        base_tracker = declare(
            self,
            "base_tracker",
            DEFAULT_BASE_BODY,
            "VRPN tracker name of the base body (the mocap node's base_body); topics: its "
            "world pose goes out on bodies/<name>",
        )
        base_tilt_deg = declare(
            self,
            "base_tilt_deg",
            0.0,
            "topics: tilt of the base body about its own x axis, deg (settable while running: "
            "a wearer changing the forearm's posture)",
            lo=-90.0,
            hi=90.0,
            read_only=False,
        )
        tip_tracker = declare(
            self,
            "tip_tracker",
            DEFAULT_TIP_BODY,
            "devices: VRPN tracker name of the tip body (the mocap node's tip_body)",
        )
        vrpn_scale = declare(
            self,
            "vrpn_position_scale",
            1.0,
            "devices: metres per streamed position unit, as the mocap node's position_scale "
            "(0.001: stream millimetres)",
            lo=1e-6,
            hi=1e6,
        )
        object_tracker = declare(
            self,
            "object_tracker",
            "object",
            "devices: VRPN tracker name of the object (mocap_node publishes bodies/<name>)",
        )
        vrpn_up = declare(
            self,
            "vrpn_up_axis",
            "z_up",
            "devices: the streamed world's up axis, as the mocap node's up_axis (z_up, y_up)",
            choices=("z_up", "y_up", "z", "y"),
        )[0]
        if self._lockstep and safety.command_timeout_s <= period_s:
            raise ConfigError(
                f"command_timeout_s {safety.command_timeout_s} must exceed lockstep_period_s "
                f"{period_s}: the watchdog would vent inside every period"
            )

        config = SimulatorConfig.load(arm_file)
        self._arm = SimulatedArm(config, seed=seed)
        log = node_log(self)
        timing = {
            "start_time_s": start_time_s,
            "clock_step_s": clock_step_s,
            "state_rate_hz": state_rate_hz,
            "pose_rate_hz": pose_rate_hz,
            "payload": None
            if payload is None
            else SimObject(payload, config.arm.gravity_direction),
            "log": log,
        }
        self._interface: HardwareInterface
        self._devices: DevicesInterface
        self._topics: TopicsInterface
        if topics:
            # The valve bridge's rules run inside the simulation.
            gate = SafetyMachine(safety, enabled=start_enabled)
            rules = EffectorRules(effector, log)
            self._sim = HardwareSim(self._arm, safety=gate, effector=rules, **timing)
            self._interface = self._topics = TopicsInterface(
                self,
                self._sim,
                gate,
                lockstep=self._lockstep,
                period_s=period_s,
                pose_reliable=pose_reliable,
                base_topic="bodies/" + topic_token(base_tracker),
            )
            self._topics.base_tilt_deg = base_tilt_deg
            self.add_on_set_parameters_callback(self._on_set_parameters)
        else:
            # The board applies what it is written, within the valves' limit.
            self._sim = HardwareSim(self._arm, max_pressure_kpa=safety.max_pressure_kpa, **timing)
            devices = DevicesInterface(
                self._sim,
                registers,
                modbus_port=modbus_port,
                vrpn_port=vrpn_port,
                base_tracker=base_tracker,
                tip_tracker=tip_tracker,
                position_scale=vrpn_scale,
                up_axis=vrpn_up,
                effector=effector.output if effector.present else None,
                object_tracker=object_tracker,
            )
            self._interface = self._devices = devices
            self.create_service(SetBool, "~/board_power", self._on_board_power)
            self.create_service(SetBool, "~/mocap_dropout", self._on_mocap_dropout)
        self._clock_pub = self.create_publisher(ClockMsg, "/clock", 10)
        self._diagnostics = Diagnostics(self, hardware_id=f"simulated arm {self._arm.fingerprint}")
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._wall_start = time.monotonic()
        self._sim_start_ns = self._sim.now_ns
        self._last_clock_wall = time.monotonic()
        self._clock_ns = -1
        if self._lockstep:
            self.create_timer(_HOLD_REPUBLISH_S / 4, self._on_hold, clock=steady)
        else:
            self.create_timer(_FREE_RUN_TICK_S, self._on_free_run, clock=steady)
        self.create_timer(_DIAGNOSTICS_PERIOD_S, self._on_diagnostics, clock=steady)
        self._publish_clock(self._sim.now_ns)
        mode = (
            f"lock-step, {period_s} s per command"
            if self._lockstep
            else f"free-running at {self._rtf}x real time"
        )
        self.get_logger().info(
            f"fake hardware ({interface}: {self._interface.description}); {mode}; "
            f"clock from {start_time_s} s; "
            f"arm {arm_label(self._arm.record())}; arm max {config.max_pressure_kpa} kPa, "
            f"valves max {safety.max_pressure_kpa} kPa; {effector.describe()}; "
            + (
                "no object"
                if payload is None
                else f"object at {list(payload.position_m)} m, capture radius "
                f"{payload.capture_radius_m} m, rests at its {payload.rest} height"
            )
        )

    def _declare_object(self) -> ObjectConfig | None:
        """Declare the object the end effector may pick up; None when there is none."""
        present = declare(
            self,
            "object_present",
            False,
            "Simulate an object at object_position_m for the end effector to pick up",
        )
        position = declare(
            self,
            "object_position_m",
            [-0.06, -0.015, 0.29],
            "Where the object starts: x, y, z in softarm_base, m",
        )
        radius = declare(
            self,
            "object_capture_radius_m",
            0.02,
            "The effector takes the object when the tip comes this close while it is on, m",
            lo=0.001,
            hi=0.5,
        )
        rest = declare(
            self,
            "object_rest",
            "pickup",
            "Where a released object lands, straight down: pickup (the height it was picked "
            "up from) or table (object_table_height_m)",
            choices=REST_RULES,
        )
        table = declare(
            self,
            "object_table_height_m",
            0.0,
            "object_rest table: the table's height against gravity in softarm_base, m",
            lo=-10.0,
            hi=10.0,
        )
        if not present:
            return None
        return ObjectConfig(tuple(position), radius, rest, table)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Take a new ``base_tilt_deg`` (topics) and publish the moved base at once.

        At once, because a lock-step clock may be holding: the wearer moves anyway.
        """
        for parameter in parameters:
            if parameter.name == "base_tilt_deg":
                self._topics.base_tilt_deg = float(parameter.value)
                self._topics.publish_base(self._sim.now_ns)
                self.get_logger().warning(
                    f"base body tilted {parameter.value} deg about its x axis"
                )
        return SetParametersResult(successful=True)

    # ----- fault injection (devices)
    def _on_board_power(
        self, request: SetBool.Request, response: SetBool.Response
    ) -> SetBool.Response:
        devices = self._devices
        devices.set_board_power(request.data)
        response.success = True
        response.message = (
            f"valve board powered on (port {devices.board.port})"
            if request.data
            else "valve board powered off"
        )
        self.get_logger().warning(f"fault injection: {response.message}")
        return response

    def _on_mocap_dropout(
        self, request: SetBool.Request, response: SetBool.Response
    ) -> SetBool.Response:
        devices = self._devices
        devices.mocap_dropout = request.data
        response.success = True
        response.message = "VRPN streams nothing" if request.data else "VRPN streams again"
        self.get_logger().warning(f"fault injection: {response.message}")
        return response

    # ----- timers
    def _on_free_run(self) -> None:
        # What was held back from the last update goes out first, behind its /clock.
        self._interface.before_free_run()
        elapsed_ns = (time.monotonic() - self._wall_start) * self._rtf * NS_PER_S
        now_ns = self._sim_start_ns + int(elapsed_ns)
        # Simulated under what was commanded up to the last update, so a setpoint
        # written since takes effect from now on, never before it was written.
        self.publish(self._sim.advance_to(now_ns))
        # The clock at every update, not only every clock_step_s: a node's clock lags
        # the simulation by up to one /clock interval, and a mocap node that maps the
        # server's stamps onto its clock would stamp its poses that much early.
        if self._clock_ns < self._sim.now_ns:
            self._publish_clock(self._sim.now_ns)
        self._interface.after_free_run()

    def _on_hold(self) -> None:
        if time.monotonic() - self._last_clock_wall >= _HOLD_REPUBLISH_S:
            self._publish_clock(self._sim.now_ns)

    def _on_diagnostics(self) -> None:
        health = hardware_health(
            self._sim, self._interface.name, self._lockstep, self._interface.report()
        )
        self._diagnostics.publish(health.level, health.message, health.values)

    # ----- publishing
    def publish(self, events: list[Event]) -> None:
        """Publish simulated events in order: the clock here, samples through the interface.

        Public because the topics interface publishes what a lock-step command produced.
        """
        for event in events:
            if isinstance(event, ValveSample):
                self._interface.publish_valve(event)
            elif isinstance(event, PoseSample):
                self._interface.publish_pose(event)
            elif isinstance(event, ClockTick):
                self._publish_clock(event.stamp_ns)

    def _publish_clock(self, stamp_ns: int) -> None:
        self._clock_pub.publish(clock_bytes(stamp_ns))
        self._clock_ns = stamp_ns
        self._last_clock_wall = time.monotonic()

    def close(self) -> None:
        """Vent the simulated valves or stop the device servers, while ROS still works."""
        self._interface.close()
        self.get_logger().info(f"fake hardware stopped at sim time {self._sim.now_s:.3f} s")


class TopicsInterface:
    """ROS topics and services with the valve bridge's rules, in lock-step or free-running.

    With ``lockstep`` every ``pressure_command`` covers ``period_s`` of simulated time,
    simulated at once; without, a command applies from when it arrives.
    """

    name = "topics"
    description = "topics"

    def __init__(
        self,
        node: FakeHardware,
        sim: HardwareSim,
        safety: SafetyMachine,
        *,
        lockstep: bool,
        period_s: float,
        pose_reliable: bool,
        base_topic: str,
    ) -> None:
        self._node = node
        self._sim = sim
        self._safety = safety
        self._lockstep = lockstep
        self._period_s = period_s
        self._state_pub = node.create_publisher(ValveState, "valve_state", STATE_QOS)
        self._effector_pub = node.create_publisher(EffectorState, "effector_state", STATE_QOS)
        pose_qos = STATE_QOS if pose_reliable else POSE_QOS
        self._pose_pub = node.create_publisher(PoseStamped, "tip_pose", pose_qos)
        self._base_pub = node.create_publisher(PoseStamped, base_topic, pose_qos)
        #: Tilt of the base body about its own x axis, deg (``base_tilt_deg``).
        self.base_tilt_deg = 0.0
        # The object's true pose: reliable, so every subscriber (either QoS) gets it.
        self._object_pub = node.create_publisher(PoseStamped, "object_pose", STATE_QOS)
        self._tip_msg = PoseWriter(_FRAME)
        self._base_msg = PoseWriter("world")
        self._object_msg = PoseWriter(_FRAME)
        self._state_msg = ValveStateWriter(_FRAME)
        self._base_pose: tuple[float, tuple] | None = None  # (tilt, pose) last published
        node.create_subscription(
            PressureCommand, "pressure_command", self._on_command, COMMAND_QOS
        )
        node.create_service(SetBool, "enable", self._on_enable)
        node.create_service(Trigger, "vent", self._on_vent)
        node.create_service(SetBool, "effector", self._on_effector)

    def _on_command(self, msg: PressureCommand) -> None:
        values = list(msg.pressure_kpa)
        if self._lockstep:
            accepted, events = self._sim.lockstep(values, self._period_s, msg.header.frame_id)
        else:
            accepted, events = self._sim.command(values, msg.header.frame_id), []
        if not accepted:
            safety = self._safety
            self._node.get_logger().warning(
                f"rejected pressure_command: {safety.last_rejection} "
                f"(rejected so far: {dict(safety.rejected)}); the last valid command stays",
                throttle_duration_sec=1.0,
            )
        self._node.publish(events)

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        if request.data:
            self._sim.enable()
            response.message = "enabled: valves follow the next command"
        else:
            self._sim.disable("disabled on request")
            response.message = "disabled: vented"
        response.success = True
        self._node.get_logger().info(response.message)
        self.publish_valve(self._sim.valve_sample())
        return response

    def _on_vent(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._sim.vent()
        response.success = True
        response.message = "vented: valves stay vented until enable"
        self._node.get_logger().info(response.message)
        self.publish_valve(self._sim.valve_sample())
        return response

    def _on_effector(
        self, request: SetBool.Request, response: SetBool.Response
    ) -> SetBool.Response:
        response.success, response.message = self._sim.grip(request.data)
        self.publish_valve(self._sim.valve_sample())
        payload = self._sim.object_pose()
        if payload is not None:
            self._publish_object(self._sim.now_ns, payload)
        return response

    def before_free_run(self) -> None:
        """Nothing: the samples go out as ``valve_state`` and ``tip_pose`` when due."""

    def after_free_run(self) -> None:
        """Nothing: commands reach the simulation as they arrive."""

    def publish_valve(self, event: ValveSample) -> None:
        """Publish ``valve_state``."""
        self._state_pub.publish(
            self._state_msg.of(
                event.stamp_ns,
                event.commanded_kpa.tolist(),
                event.measured_kpa.tolist(),
                enabled=event.enabled,
                status=event.status,
                detail=event.detail,
            )
        )
        # Without an effector (kind none) no stream: a campaign's bag would hold as many
        # effector_state messages as valve_state ones, all saying "none".
        if event.effector is not None and event.effector.kind != "none":
            self._effector_pub.publish(effector_msg(event.effector, to_stamp(event.stamp_ns)))

    def publish_pose(self, event: PoseSample) -> None:
        """Publish ``tip_pose``, the base in ``world`` (a dropout: neither), ``object_pose``."""
        if event.payload is not None:
            self._publish_object(event.stamp_ns, event.payload)
        sample = event.sample
        if not sample.valid[0]:
            return
        self._pose_pub.publish(
            self._tip_msg.of(
                sample.position_m[0].tolist(), sample.orientation_xyzw[0].tolist(), event.stamp_ns
            )
        )
        self.publish_base(event.stamp_ns)

    def publish_base(self, stamp_ns: int) -> None:
        """Publish the base body's world pose, tilted by ``base_tilt_deg`` about its x axis."""
        tilt_deg = self.base_tilt_deg
        if self._base_pose is None or self._base_pose[0] != tilt_deg:
            position, orientation = self._sim.arm.base_pose_world()
            tilt = quat_from_rotation_vector(np.array([math.radians(tilt_deg), 0.0, 0.0]))
            base = quat_multiply(orientation[0], tilt)
            self._base_pose = (tilt_deg, (position[0].tolist(), base.tolist()))
        self._base_pub.publish(self._base_msg.of(*self._base_pose[1], stamp_ns))

    def _publish_object(self, stamp_ns: int, payload: ObjectPose) -> None:
        self._object_pub.publish(
            self._object_msg.of(payload.position_m, payload.orientation_xyzw, stamp_ns)
        )

    def report(self) -> InterfaceReport:
        """The valve gate's counters, status and rejections."""
        return safety_report(self._safety)

    def close(self) -> None:
        """Vent the simulated valves and say so on ``valve_state``."""
        self._sim.disable("vented on shutdown")
        self.publish_valve(self._sim.valve_sample())
        wait_delivered([self._state_pub, self._effector_pub])


def main(args: list[str] | None = None) -> int:
    """Run the fake hardware until SIGINT or SIGTERM."""
    return run_node(FakeHardware, args, executor="events")


if __name__ == "__main__":
    raise SystemExit(main())
