"""The fake hardware's two faces, and its health, without ROS.

``fake_hardware`` runs a ``HardwareSim`` behind one of two interfaces, chosen once
when it starts; both have the methods of ``HardwareInterface``:

- ``topics`` (``TopicsInterface``, in the node: it is made of ROS publishers,
  subscriptions and services) talks ROS directly, with the valve bridge's rules
  (``SafetyMachine``) inside the simulation; ``safety_report`` is its part of the
  diagnostics;
- ``devices`` (``DevicesInterface``, here) serves the hardware's own protocols on
  127.0.0.1: a Modbus TCP valve board that ``valve_bridge`` drives (its setpoints
  are applied as written while its enable coil is on) and a VRPN server streaming
  the base and tip bodies in the mocap ``world`` frame for the mocap node, in the
  units and with the up axis it is told (``position_scale``, ``up_axis``); the board
  serves the end effector's output too, and what is written there is the simulated
  effector; with an object, it streams as one more body (``object_tracker``).

``hardware_health`` is what the node reports on ``/diagnostics`` once a second.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from softarm_common.health import Health, Level
from softarm_driver.valves.registers import EffectorOutput, RegisterMap
from softarm_driver.valves.safety import SafetyMachine
from softarm_mocap.frames import Y_UP_TO_Z_UP, Pose, WorldFrame
from softarm_mocap.vrpn import FrameReport, VrpnServer
from softarm_sim.hardware import HardwareSim, PoseSample, ValveSample
from softarm_sim.valve_board import ValveBoard


@dataclass(frozen=True)
class InterfaceReport:
    """An interface's part of the diagnostics: key-values, and a warning ('' when none)."""

    values: dict[str, object] = field(default_factory=dict)
    warning: str = ""


class HardwareInterface(Protocol):
    """How the simulated hardware meets the world (the node picks one at start)."""

    #: ``topics`` or ``devices`` (the node's ``interface`` parameter).
    name: str

    @property
    def description(self) -> str:
        """Where the hardware can be reached, for the node's start-up log line."""
        ...

    def before_free_run(self) -> None:
        """Send what was held back from the last free-running update."""
        ...

    def after_free_run(self) -> None:
        """Hand out the new readings; take what was commanded since, for the next update."""
        ...

    def publish_valve(self, event: ValveSample) -> None:
        """Make a valve state sample known."""
        ...

    def publish_pose(self, event: PoseSample) -> None:
        """Make a mocap sample known (a dropout is not published)."""
        ...

    def report(self) -> InterfaceReport:
        """The interface's part of the diagnostics."""
        ...

    def close(self) -> None:
        """Vent or stop serving, while the node can still publish."""
        ...


def safety_report(safety: SafetyMachine) -> InterfaceReport:
    """The valve gate's counters and state; rejected commands make it a warning."""
    values: dict[str, object] = dict(safety.counters())
    values["status"] = safety.status.name
    values["last_rejection"] = safety.last_rejection
    rejected = sum(safety.rejected.values())
    return InterfaceReport(values, f"{rejected} commands rejected" if rejected else "")


def hardware_health(
    sim: HardwareSim, interface: str, lockstep: bool, report: InterfaceReport
) -> Health:
    """The fake hardware's status: simulated time and counters, plus the interface's part."""
    counters = sim.counters
    values: dict[str, object] = {
        "interface": interface,
        "lockstep": lockstep,
        "sim_time_s": f"{sim.now_s:.3f}",
        "periods": counters.periods,
        "valve_samples": counters.valve_samples,
        "pose_samples": counters.pose_samples,
        "mocap_dropouts": counters.dropouts,
        "clock_ticks": counters.clock_ticks,
        **report.values,
    }
    message = f"simulated arm at {sim.now_s:.3f} s"
    if report.warning:
        return Health(Level.WARN, f"{message}; {report.warning}", values)
    return Health(Level.OK, message, values)


class DevicesInterface:
    """A Modbus TCP valve board and a VRPN server on 127.0.0.1, fed by the simulation."""

    name = "devices"

    def __init__(
        self,
        sim: HardwareSim,
        registers: RegisterMap | None = None,
        *,
        modbus_port: int = 0,
        vrpn_port: int = 0,
        base_tracker: str,
        tip_tracker: str,
        position_scale: float = 1.0,
        up_axis: str = "z",
        effector: EffectorOutput | None = None,
        object_tracker: str = "object",
    ) -> None:
        self._sim = sim
        self._arm = sim.arm
        # What the server streams: the Z-up metre world pose turned into the frame a
        # mocap node with this position_scale and up_axis turns back.
        frame = WorldFrame(position_scale, up_axis)
        self._to_raw = (Y_UP_TO_Z_UP.inverse() if up_axis == "y" else Pose.identity(), frame)
        #: Fault injection: while true, VRPN streams nothing (the bodies are occluded).
        self.mocap_dropout = False
        #: Mocap frames captured in the last update, streamed at the next (before_free_run).
        self._unsent: list[tuple[list[FrameReport], float]] = []
        self._base_tracker = base_tracker
        self._tip_tracker = tip_tracker
        self._object_tracker = object_tracker
        self.board = ValveBoard(registers, port=modbus_port, effector=effector).start()
        try:
            self.vrpn = VrpnServer(host="127.0.0.1", port=vrpn_port).start()
        except OSError:
            self.board.stop()
            raise

    @property
    def description(self) -> str:
        """The ports served and the tracker names streamed."""
        return (
            f"Modbus board on 127.0.0.1:{self.board.port}, "
            f"VRPN on 127.0.0.1:{self.vrpn.port} "
            f"(trackers {self._base_tracker}, {self._tip_tracker})"
        )

    def before_free_run(self) -> None:
        """Stream the last update's mocap frames: the /clock covering them went out with it.

        A mocap node maps the server's stamps onto its own clock by the least delay it
        sees; a frame that reached it before the /clock of its capture time would set
        that delay below zero and stamp every pose early. One update late (20 ms of wall
        time), a frame finds its capture time on the node's clock unless that /clock
        was delivered later still.
        """
        frames, self._unsent = self._unsent, []
        for frame, time_s in frames:
            self.vrpn.publish_frame(frame, time_s=time_s)

    def after_free_run(self) -> None:
        """Sensor readings into the board's input registers; its setpoints to the valves."""
        board = self.board
        if board.serving:
            board.set_measured_kpa(self._arm.measured_kpa[0])
        self._sim.set_setpoints(board.setpoints_kpa(), board.enabled(), board.effector_on())

    def set_board_power(self, on: bool) -> None:
        """Fault injection: cut the valve board's power (it stops answering) or restore it."""
        if on:
            self.board.power_on()
        else:
            self.board.power_off()

    def publish_valve(self, event: ValveSample) -> None:
        """Nothing: the valve bridge reads the board and publishes the valve state itself."""

    def publish_pose(self, event: PoseSample) -> None:
        """Queue the base and the tip, in the mocap world frame, for the next update's stream.

        A dropout streams nothing.
        """
        sample = event.sample
        if not sample.valid[0] or self.mocap_dropout:
            return
        # Stamped with the simulated world's clock, as XINGYING stamps with its own.
        time_s = event.stamp_ns / 1e9
        base_position, base_orientation = self._arm.base_pose_world()
        position, orientation = self._arm.to_world(
            sample.position_m[0], sample.orientation_xyzw[0]
        )
        frame = [
            FrameReport(self._base_tracker, *self._raw(base_position[0], base_orientation[0])),
            FrameReport(self._tip_tracker, *self._raw(position, orientation)),
        ]
        payload = event.payload
        if payload is not None:
            position, orientation = self._arm.to_world(
                payload.position_m, payload.orientation_xyzw
            )
            frame.append(FrameReport(self._object_tracker, *self._raw(position, orientation)))
        self._unsent.append((frame, time_s))

    def _raw(self, position: np.ndarray, orientation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A Z-up world pose in metres as the server streams it."""
        turn, frame = self._to_raw
        if frame.up_axis == "z" and frame.position_scale == 1.0:
            return position, orientation
        pose = turn.compose(Pose.of(position, orientation))
        return pose.position / frame.position_scale, pose.orientation

    def report(self) -> InterfaceReport:
        """The board's coil and write count and the VRPN clients connected."""
        return InterfaceReport(
            {
                "board_enabled": self.board.enabled(),
                "board_powered": self.board.serving,
                "mocap_dropout": self.mocap_dropout,
                "board_writes": self.board.write_count,
                "board_effector_on": self.board.effector_on(),
                "vrpn_clients": self.vrpn.client_count,
            }
        )

    def close(self) -> None:
        """Stop serving both protocols."""
        self.vrpn.stop()
        self.board.stop()
