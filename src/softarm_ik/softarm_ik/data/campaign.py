"""The paper's data collection protocol (section II.B), as pure, seeded functions.

A campaign is a sequence of frames, one every ``period_s`` (3 s in the paper). Every
``interp_frames + 1`` frames a new random *target* is drawn: a three-dimensional
actuation vector whose components sum to ``total_kpa`` (a Dirichlet draw scaled to
that sum), expanded to the six channels according to ``mode``:

- ``duplicate``: both segments get the same vector (the paper's default);
- ``mirrored``: segment 2 gets ``(total_kpa - v) / 2``, which has the same sum and
  bends the other way (an S shape);
- ``independent``: segment 2 gets its own fixed-sum draw.

The frames between two targets interpolate linearly from one to the next; each frame
then gets zero-mean Gaussian noise of ``noise_kpa`` per channel and is clipped to
``[0, max_pressure_kpa]``.

Everything random about target ``j`` (the vector and the noise of the frames that
follow it) comes from a generator seeded by ``(seed, j)`` alone, so frame ``k`` is
the same whether a campaign starts at 0 or resumes at ``k``.

``simulate_campaign`` drives ``softarm_sim.SimulatedArm`` with this schedule,
without ROS, to make training data offline.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from softarm_common.channels import N_CHANNELS, PRESSURE_CEILING_KPA
from softarm_common.errors import ConfigError
from softarm_sim import SimulatedArm, SimulatorConfig

MODES: tuple[str, ...] = ("duplicate", "mirrored", "independent")

#: Sections per segment: three actuators.
_PER_SEGMENT = N_CHANNELS // 2


@dataclass(frozen=True)
class CollectionConfig:
    """The parameters of one collection campaign (all pressures gauge kPa)."""

    total_kpa: float = 250.0
    mode: str = "duplicate"
    noise_kpa: float = 10.0
    interp_frames: int = 4
    max_pressure_kpa: float = PRESSURE_CEILING_KPA
    period_s: float = 3.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"collection mode {self.mode!r}: allowed {', '.join(MODES)}")
        if not 0.0 < self.max_pressure_kpa <= PRESSURE_CEILING_KPA:
            raise ConfigError(
                f"max_pressure_kpa {self.max_pressure_kpa} must be in (0, "
                f"{PRESSURE_CEILING_KPA}] kPa"
            )
        if not 0.0 <= self.total_kpa <= 3 * self.max_pressure_kpa:
            raise ConfigError(
                f"total_kpa {self.total_kpa} must be in [0, 3 * max_pressure_kpa = "
                f"{3 * self.max_pressure_kpa}] kPa"
            )
        if not 0.0 <= self.noise_kpa <= self.max_pressure_kpa:
            raise ConfigError(f"noise_kpa {self.noise_kpa} must be in [0, max_pressure_kpa]")
        if self.interp_frames < 0:
            raise ConfigError(f"interp_frames {self.interp_frames} must be >= 0")
        if not self.period_s > 0.0:
            raise ConfigError(f"period_s {self.period_s} must be > 0")

    def to_dict(self) -> dict[str, Any]:
        """Return the parameters as a plain dict (for provenance)."""
        return asdict(self)


@dataclass(frozen=True)
class Schedule:
    """The seeded command sequence of one campaign: ``frame(k)`` is pure in ``k``."""

    config: CollectionConfig = field(default_factory=CollectionConfig)
    seed: int = 0

    @property
    def spacing(self) -> int:
        """Frames from one target to the next."""
        return self.config.interp_frames + 1

    def target(self, j: int) -> np.ndarray:
        """Return the six-channel target ``j`` (before noise and clipping)."""
        return _block(self.config, self.seed, j)[0]

    def frame(self, k: int) -> np.ndarray:
        """Return the six pressures commanded at frame ``k`` (noise added, clipped)."""
        if k < 0:
            raise ConfigError(f"frame index {k} must be >= 0")
        j, i = divmod(k, self.spacing)
        target, noise = _block(self.config, self.seed, j)
        alpha = i / self.spacing
        base = (1.0 - alpha) * target + alpha * _block(self.config, self.seed, j + 1)[0]
        return np.clip(base + noise[i], 0.0, self.config.max_pressure_kpa)

    def frames(self, start: int, stop: int) -> np.ndarray:
        """Return frames ``start`` to ``stop - 1`` as an (n, 6) array."""
        return np.array([self.frame(k) for k in range(start, stop)]).reshape(-1, N_CHANNELS)


@lru_cache(maxsize=4096)
def _block(config: CollectionConfig, seed: int, j: int) -> tuple[np.ndarray, np.ndarray]:
    """Target ``j`` and the noise of the frames from it to the next, from ``(seed, j)``."""
    rng = np.random.default_rng([int(seed), int(j)])
    first = _fixed_sum(rng, config.total_kpa)
    if config.mode == "duplicate":
        second = first
    elif config.mode == "mirrored":
        second = (config.total_kpa - first) / 2.0
    else:
        second = _fixed_sum(rng, config.total_kpa)
    noise = rng.normal(0.0, config.noise_kpa, size=(config.interp_frames + 1, N_CHANNELS))
    target = np.concatenate([first, second])
    target.flags.writeable = False
    noise.flags.writeable = False
    return target, noise


def _fixed_sum(rng: np.random.Generator, total_kpa: float) -> np.ndarray:
    """Three non-negative pressures summing to ``total_kpa``, uniform on the simplex."""
    return rng.dirichlet(np.ones(_PER_SEGMENT)) * total_kpa


@dataclass
class CampaignArrays:
    """What a campaign measured, one row per frame (what a Dataset is made of).

    ``time_s`` is when frame ``k``'s command was applied; the pressures measured and
    the tip pose are those at the end of the frame (``time_s + period_s``).
    """

    time_s: np.ndarray
    commanded_kpa: np.ndarray
    measured_kpa: np.ndarray
    tip_position_m: np.ndarray
    tip_orientation_xyzw: np.ndarray
    valid: np.ndarray
    arm_config: dict[str, Any]
    collection: dict[str, Any]


def simulate_campaign(
    config: SimulatorConfig,
    n_frames: int,
    seed: int = 0,
    *,
    collection: CollectionConfig | None = None,
    start_frame: int = 0,
    arm_seed: int | None = None,
) -> CampaignArrays:
    """Run ``n_frames`` frames of the protocol on a ``SimulatedArm``, without ROS.

    ``config`` is the ``softarm_sim.SimulatorConfig`` of the arm; ``seed`` seeds the
    schedule and (unless ``arm_seed`` is given) the arm's noise and variation. One
    frame: apply the command for ``period_s`` of arm time, then read the pressure
    sensors and take one mocap sample (a dropout makes the frame invalid).
    """
    if n_frames < 0:
        raise ConfigError(f"n_frames {n_frames} must be >= 0")
    collection = collection or CollectionConfig(max_pressure_kpa=config.max_pressure_kpa)
    if collection.max_pressure_kpa > config.max_pressure_kpa:
        raise ConfigError(
            f"collection max_pressure_kpa {collection.max_pressure_kpa} exceeds the arm's "
            f"max_pressure_kpa {config.max_pressure_kpa}"
        )
    schedule = Schedule(collection, seed)
    arm = SimulatedArm(config, seed=seed if arm_seed is None else arm_seed)
    arm.reset()
    period = collection.period_s
    time_s = np.empty(n_frames)
    commanded = schedule.frames(start_frame, start_frame + n_frames)
    measured = np.empty((n_frames, N_CHANNELS))
    position = np.empty((n_frames, 3))
    orientation = np.empty((n_frames, 4))
    valid = np.empty(n_frames, dtype=bool)
    for row in range(n_frames):
        time_s[row] = arm.time_s
        arm.step(commanded[row], period)
        measured[row] = np.asarray(arm.measured_kpa).reshape(-1)[:N_CHANNELS]
        sample = arm.mocap_sample()
        position[row] = np.asarray(sample.position_m).reshape(-1)[:3]
        orientation[row] = np.asarray(sample.orientation_xyzw).reshape(-1)[:4]
        valid[row] = bool(np.asarray(sample.valid).reshape(-1)[0])
    return CampaignArrays(
        time_s=time_s,
        commanded_kpa=commanded,
        measured_kpa=measured,
        tip_position_m=position,
        tip_orientation_xyzw=orientation,
        valid=valid,
        arm_config=arm.record(),
        collection={
            **collection.to_dict(),
            "seed": seed,
            "start_frame": start_frame,
            "n_frames": n_frames,
        },
    )
