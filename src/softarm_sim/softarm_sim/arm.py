"""The simulated two-segment soft arm: actuators, constant-curvature kinematics, sag, sensors.

A batch of ``batch`` arms shares one physical arm (the per-arm variation of the
actuator gains is drawn from ``seed``) and runs independent command streams, so the
true state of each batch member equals an independent run of that stream. Sensor
noise and mocap dropouts come from their own random streams (also from ``seed``):
the same seed and the same calls give the same data.

Gravity sag (quasi-static, horizontal mount): each segment gets an extra curvature
towards gravity of ``sag_compliance_per_m2 * h / (1 + p_mean / sag_stiffening_kpa)``,
where ``h`` is the horizontal lever from the segment's base to the arm tip (from the
unsagged shape) and ``p_mean`` the segment's mean chamber pressure: the sag grows as
the arm reaches out and shrinks as its actuators stiffen.

The geometry is the arm description's (``config.arm``): each segment's length, offset
and actuator angles, and a rigid tool after segment 2 (light: it adds no sag).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from softarm_common.channels import N_CHANNELS
from softarm_common.errors import CommandRejectedError, SoftarmError
from softarm_common.geometry import (
    compose,
    conjugate,
    dot,
    quat_from_rotation_vector,
    quat_multiply,
    rotate,
    sqrt,
)
from softarm_common.kinematics import arc, arm_rings, chain, per_segment
from softarm_sim.actuator import ActuatorBank
from softarm_sim.config import SimulatorConfig


class SimulationError(SoftarmError, ValueError):
    """The simulator was asked for something it cannot do (a bad time step, batch)."""


@dataclass(frozen=True)
class MocapSample:
    """One motion-capture sample of the tip in ``softarm_base``, with noise and dropouts."""

    position_m: np.ndarray
    orientation_xyzw: np.ndarray
    valid: np.ndarray


class SimulatedArm:
    """A batch of simulated arms stepped in arm time (no ROS)."""

    def __init__(self, config: SimulatorConfig, seed: int = 0, batch: int = 1) -> None:
        if int(batch) < 1:
            raise SimulationError(f"batch must be at least 1, got {batch}")
        self.config = config
        self.seed = int(seed)
        self.batch = int(batch)
        variation, self._sensor_seed, self._mocap_seed = np.random.SeedSequence(self.seed).spawn(3)
        spread = np.random.default_rng(variation).standard_normal(N_CHANNELS)
        #: This arm's actuator gains (1 = nominal), fixed by the seed.
        self.gains = np.clip(1.0 + config.gain_variation * spread, 0.5, 1.5)
        self._actuators = ActuatorBank(config, self.gains, self.batch)
        arm = config.arm
        gravity = np.asarray(arm.gravity_direction, dtype=float)
        self._gravity = gravity / np.linalg.norm(gravity)
        self._base_position = np.asarray(config.base_in_world_position_m, dtype=float)
        self._base_orientation = np.asarray(config.base_in_world_orientation_xyzw, dtype=float)
        self._gravity_parts = tuple(self._gravity.tolist())
        # Per segment: its length, and the least-squares fit of its curvature to its
        # actuators' lengths (kinematics.curvature_from_lengths) as gain and directions.
        lengths = per_segment(arm.segment_lengths_m)
        self._segment_m = lengths.tolist()
        self._fit_gain = (-2.0 / (3.0 * lengths * per_segment(arm.actuator_offsets_m))).tolist()
        self._fit_directions = [ring.T.tolist() for ring in arm_rings(arm.actuator_angles_deg)]
        self._tool_m = float(arm.tool_length_m)
        self.reset()

    def record(self) -> dict:
        """This arm's identity: description, mechanics and seed (``SimulatorConfig.record``)."""
        return self.config.record(self.seed)

    @property
    def fingerprint(self) -> str:
        """This simulated arm's fingerprint (description, mechanics, seed)."""
        return str(self.record()["fingerprint"])

    def reset(self) -> None:
        """Back to time zero, vented and relaxed, with the noise streams restarted."""
        self._actuators.reset()
        self._sensor_rng = np.random.default_rng(self._sensor_seed)
        self._mocap_rng = np.random.default_rng(self._mocap_seed)
        self.time_s = 0.0
        self.commanded_kpa = np.zeros((self.batch, N_CHANNELS))
        self._read_sensors()
        self._pose: tuple[np.ndarray, np.ndarray] | None = None

    def step(self, command_kpa: np.ndarray, dt_s: float) -> None:
        """Hold ``command_kpa`` ((batch, 6) or (6,), kPa) for ``dt_s`` seconds of arm time.

        Raises ``CommandRejectedError`` for a wrong shape or a non-finite value; the
        command is clipped to ``[0, max_pressure_kpa]`` as the valves would.
        """
        command = np.asarray(command_kpa, dtype=float)
        if command.shape not in ((N_CHANNELS,), (self.batch, N_CHANNELS)):
            raise CommandRejectedError(
                f"command shape {command.shape}: expected ({N_CHANNELS},) or "
                f"({self.batch}, {N_CHANNELS})"
            )
        if not np.isfinite(command).all():
            raise CommandRejectedError("command holds NaN or infinity; nothing applied")
        if not (dt_s > 0 and np.isfinite(dt_s)):
            raise SimulationError(f"dt_s must be a positive number of seconds, got {dt_s}")
        command = np.clip(command, 0.0, self.config.max_pressure_kpa)
        self.commanded_kpa = np.broadcast_to(command, (self.batch, N_CHANNELS)).copy()
        self._actuators.step(self.commanded_kpa, float(dt_s))
        self.time_s += float(dt_s)
        self._read_sensors()
        self._pose = None

    def _read_sensors(self) -> None:
        noise = self._sensor_rng.standard_normal((self.batch, N_CHANNELS))
        self.measured_kpa = self._actuators.pressure_kpa + self.config.pressure_noise_kpa * noise

    @property
    def applied_kpa(self) -> np.ndarray:
        """Chamber pressure (batch, 6) after the valve lag, kPa (noise-free)."""
        return self._actuators.pressure_kpa

    @property
    def elongation_m(self) -> np.ndarray:
        """Actuator elongation (batch, 6), m (the hysteretic state)."""
        return self._actuators.elongation_m

    @property
    def curvatures(self) -> np.ndarray:
        """Both segments' curvature vectors (batch, 2, 2), 1/m, including gravity sag."""
        return self._shape()[0]

    def _shape(self) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """Both segments' curvatures (batch, 2, 2) and the tip pose, sag included.

        Written on components (``kinematics.arc``): a batch of one, the lock-step
        simulation's case at every sample, runs on Python floats.
        """
        config = self.config
        elongation, pressure = self._actuators.elongation_m, self._actuators.pressure_kpa
        if self.batch == 1:
            lengths, kpa = elongation[0].tolist(), pressure[0].tolist()
        else:
            lengths, kpa = list(elongation.T), list(pressure.T)
        # The fit ignores common-mode length, so elongations serve as well as lengths.
        curvatures = [
            self._fit(segment, lengths[3 * segment : 3 * segment + 3]) for segment in (0, 1)
        ]
        if config.sag_compliance_per_m2 != 0:
            first = arc(*curvatures[0], self._segment_m[0])
            mid_orientation = first[1]
            reach = rotate(mid_orientation, arc(*curvatures[1], self._segment_m[1])[0])
            gravity = self._gravity_parts
            levers = (tuple(a + b for a, b in zip(first[0], reach, strict=True)), reach)
            local = rotate(conjugate(mid_orientation), gravity)  # in segment 2's base
            for segment, (lever, down) in enumerate(zip(levers, (gravity, local), strict=True)):
                along = dot(lever, gravity)
                across = [c - along * g for c, g in zip(lever, gravity, strict=True)]
                horizontal = sqrt(dot(across, across))
                mean_kpa = sum(kpa[3 * segment : 3 * segment + 3]) / 3
                magnitude = (
                    config.sag_compliance_per_m2
                    * horizontal
                    / (1.0 + mean_kpa / config.sag_stiffening_kpa)
                )
                kx, ky = curvatures[segment]
                curvatures[segment] = (kx + magnitude * down[0], ky + magnitude * down[1])
        tip = chain(
            arc(*curvatures[0], self._segment_m[0]), arc(*curvatures[1], self._segment_m[1])
        )
        if self._tool_m:
            tip = chain(tip, ((0.0, 0.0, self._tool_m), (0.0, 0.0, 0.0, 1.0)))
        position, orientation = (self._join(parts) for parts in tip)
        return self._join([c for k in curvatures for c in k]).reshape(-1, 2, 2), (
            position,
            orientation,
        )

    def _fit(self, segment: int, lengths: list) -> tuple:
        """Segment ``segment``'s curvature components from its three actuator lengths."""
        gain = self._fit_gain[segment]
        return tuple(gain * dot(lengths, axis) for axis in self._fit_directions[segment])

    def _join(self, parts: list | tuple) -> np.ndarray:
        """Components back into an array (batch, n)."""
        if self.batch == 1:
            return np.array([parts])
        return np.stack(np.broadcast_arrays(*parts), axis=-1)

    def _tip(self) -> tuple[np.ndarray, np.ndarray]:
        if self._pose is None:
            self._pose = self._shape()[1]
        return self._pose

    @property
    def tip_position_m(self) -> np.ndarray:
        """True tip position (batch, 3) in ``softarm_base``, m."""
        return self._tip()[0]

    @property
    def tip_orientation_xyzw(self) -> np.ndarray:
        """True tip orientation (batch, 4) in ``softarm_base``."""
        return self._tip()[1]

    def mocap_sample(self) -> MocapSample:
        """What the mocap sees now: the tip pose with noise; dropouts are NaN and invalid."""
        config = self.config
        rng = self._mocap_rng
        position, orientation = self._tip()
        position = position + config.mocap_noise_m * rng.standard_normal((self.batch, 3))
        wobble = config.mocap_orientation_noise_rad * rng.standard_normal((self.batch, 3))
        orientation = quat_multiply(orientation, quat_from_rotation_vector(wobble))
        valid = rng.random(self.batch) >= config.mocap_dropout_probability
        position[~valid] = np.nan
        orientation[~valid] = np.nan
        return MocapSample(position_m=position, orientation_xyzw=orientation, valid=valid)

    def to_world(
        self, position_m: np.ndarray, orientation_xyzw: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """A pose in ``softarm_base`` expressed in the mocap ``world`` frame."""
        return compose(self._base_position, self._base_orientation, position_m, orientation_xyzw)

    def base_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        """The base body's pose in ``world``: position (batch, 3), orientation (batch, 4)."""
        return (
            np.broadcast_to(self._base_position, (self.batch, 3)).copy(),
            np.broadcast_to(self._base_orientation, (self.batch, 4)).copy(),
        )

    def tip_pose_world(self) -> tuple[np.ndarray, np.ndarray]:
        """The tip body's true pose in ``world``: position (batch, 3), orientation (batch, 4)."""
        return self.to_world(*self._tip())
