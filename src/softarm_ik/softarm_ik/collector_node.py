"""``collector``: publish the paper's data collection campaign on ``pressure_command``.

One frame every ``period_s`` of the node clock: frame ``k`` of the seeded schedule
(``softarm_ik.data.campaign``) is published when the clock reaches
``first_time + (k - start_frame) * period_s``. The first one goes out as soon as
``min_subscribers`` subscriptions are matched and discovery has settled
(``softarm_common.ros.gate``; and, under ``use_sim_time``, once a ``/clock`` has
arrived), so in lock-step with ``fake_hardware`` every command
starts the next simulated period (contract 2). After the last frame's period the
node finishes and exits 0. Resume an interrupted campaign with ``start_frame``.
"""

from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from softarm_common.arm import arm_label, description_of, load_arm
from softarm_common.periodic import PeriodicSchedule
from softarm_common.ros import COMMAND_QOS, declare, run_node
from softarm_common.ros.gate import SubscriberGate
from softarm_ik.data.campaign import MODES, CollectionConfig, Schedule
from softarm_msgs.msg import PressureCommand

#: How often the node looks at its clock (wall time), s.
_POLL_S = 0.002


class Collector(Node):
    """Publishes frames ``start_frame`` to ``n_frames - 1`` of a collection campaign."""

    def __init__(self) -> None:
        super().__init__("collector")
        period = declare(self, "period_s", 3.0, "time between frames, s", lo=0.01, hi=3600.0)
        self.n_frames = declare(self, "n_frames", 13000, "frames in the campaign", lo=1, hi=10**7)
        self.start_frame = declare(
            self, "start_frame", 0, "first frame to publish (resume)", lo=0, hi=10**7
        )
        seed = declare(self, "seed", 0, "seed of the schedule", lo=0, hi=2**31 - 1)
        total = declare(
            self,
            "total_kpa",
            250.0,
            "sum of each target's three pressures, kPa",
            lo=0.0,
            hi=750.0,
        )
        mode = declare(self, "mode", "duplicate", "how segment 2 gets its target", choices=MODES)
        noise = declare(
            self, "noise_kpa", 3.0, "zero-mean noise per channel, kPa", lo=0.0, hi=250.0
        )
        interp = declare(
            self, "interp_frames", 4, "interpolated frames between targets", lo=0, hi=10000
        )
        limit = declare(
            self,
            "max_pressure_kpa",
            250.0,
            "commands are clipped to [0, this], kPa",
            lo=1.0,
            hi=250.0,
        )
        self.min_subscribers = declare(
            self,
            "min_subscribers",
            1,
            "matched subscriptions needed before the first command (the valves, a recorder)",
            lo=0,
            hi=100,
        )
        self.frame_id = declare(self, "frame_id", "softarm_base", "header frame_id")
        arm = load_arm(
            declare(
                self,
                "arm",
                "",
                "the arm (description YAML or record JSON; bringup passes its top-level arm); "
                "its max_pressure_kpa caps the commands; '' = the packaged arm.yaml",
            )
        )
        limit = min(limit, description_of(arm).max_pressure_kpa)
        config = CollectionConfig(
            total_kpa=total,
            mode=mode,
            noise_kpa=noise,
            interp_frames=interp,
            max_pressure_kpa=limit,
            period_s=period,
        )
        self.schedule = Schedule(config, seed)
        self.frames = PeriodicSchedule.every(
            period, start_step=self.start_frame, stop_step=self.n_frames
        )
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self.publisher = self.create_publisher(PressureCommand, "pressure_command", COMMAND_QOS)
        self.listeners = SubscriberGate(self, {"pressure_command": self.min_subscribers})
        self._wall_start = 0.0
        self._last_log = 0.0
        self.finished = self.frames.exhausted
        self.create_timer(_POLL_S, self._tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"campaign: frames {self.start_frame} to {self.n_frames - 1}, one every {period} s "
            f"({'sim' if self.sim_time else 'system'} time), seed {seed}, {config}, "
            f"arm {arm_label(arm)}"
        )

    def _tick(self) -> None:
        if self.finished:
            return
        now = self.get_clock().now().nanoseconds
        if not self.frames.started:
            if self.sim_time and now == 0:
                return
            if not self.listeners.check():
                return
            self.frames.start(now)
            self._wall_start = time.monotonic()
        if self.frames.finished(now):
            self.finished = True
            self.get_logger().info(f"campaign done: {self.frames.sent} frames published")
            return
        frame = self.frames.due(now)
        if frame is None:
            return
        message = PressureCommand()
        message.header.stamp = self.get_clock().now().to_msg()
        message.header.frame_id = self.frame_id
        message.pressure_kpa = self.schedule.frame(frame).tolist()
        self.publisher.publish(message)
        self.frames.advance()
        self._progress(frame)

    def _progress(self, frame: int) -> None:
        done, left = self.frames.sent, self.frames.remaining or 0
        total = done + left
        wall = time.monotonic() - self._wall_start
        if done not in (1, total) and wall - self._last_log < 10.0:
            return
        self._last_log = wall
        arm_left = left * self.frames.period_ns / 1e9
        wall_left = wall / done * left if done else float("nan")
        self.get_logger().info(
            f"frame {frame}: {done}/{total} done, left {arm_left:.0f} s of arm "
            f"time, about {wall_left:.0f} s of wall time"
        )


def main(args: list[str] | None = None) -> int:
    """Run the campaign; exit 0 once its last frame's period has passed."""
    return run_node(Collector, args)
