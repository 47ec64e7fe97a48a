"""The forearm's posture, without ROS: tilt, the campaign's reference, and its judge.

The arm is worn on the forearm, and the learned model only knows the forearm posture
held while its data were collected: gravity pulls the actuators differently in
another posture, so the model's answers drift. The base body (``bodies/arm_base``,
``world`` frame, Z up) says how the forearm is held now.

- ``tilt_deg``: how far the base's z axis leans from the world's up axis, degrees
  (what a person reads: "the forearm is tilted 30 degrees").
- ``angle_between_deg``: the rotation from one base orientation to another, degrees
  (what is judged: the current posture against the reference).
- ``mean_quaternion``: the mean orientation of many samples (eigenvector method), the
  campaign's reference that training stores in the model file (``BaseReference``).
- ``PostureMonitor``: OK, WARN beyond ``warn_deg``, LIMIT beyond ``limit_deg``; NONE
  before any base pose and STALE when the last one is older than ``stale_s``. Once at
  LIMIT it stays ``blocked`` until the posture is back below ``warn_deg`` (so a
  posture hovering at the limit does not toggle the commands on and off).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from softarm_common.errors import ConfigError
from softarm_common.geometry import quat_normalize, unit
from softarm_common.health import Health, Level

# The judge runs on each base pose (hundreds a second), so it works on Python floats.


def tilt_deg(orientation_xyzw: Sequence[float]) -> float:
    """The angle between the base body's z axis and the world's up axis, degrees."""
    x, y, _, _ = unit([float(c) for c in orientation_xyzw])
    up = 1.0 - 2.0 * (x * x + y * y)  # the world-z component of the body's rotated z axis
    return math.degrees(math.acos(min(max(up, -1.0), 1.0)))


def angle_between_deg(a_xyzw: Sequence[float], b_xyzw: Sequence[float]) -> float:
    """The angle of the rotation taking orientation ``a`` to ``b``, degrees (0 to 180)."""
    a = unit([float(c) for c in a_xyzw])
    b = unit([float(c) for c in b_xyzw])
    dot = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
    return math.degrees(2.0 * math.acos(min(dot, 1.0)))


def mean_quaternion(quaternions_xyzw: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """The mean orientation of unit quaternions (n, 4), w >= 0.

    The eigenvector of the largest eigenvalue of ``sum w q q^T`` (Markley et al. 2007):
    it minimises the summed squared chordal distance, and ``q`` and ``-q`` (the same
    orientation) count alike, which a plain average gets wrong.
    """
    q = np.asarray(quaternions_xyzw, dtype=float).reshape(-1, 4)
    if len(q) == 0:
        raise ValueError("mean_quaternion needs at least one quaternion")
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w = np.ones(len(q)) if weights is None else np.asarray(weights, dtype=float)
    scatter = (q * w[:, None]).T @ q
    _, vectors = np.linalg.eigh(scatter)
    return quat_normalize(vectors[:, -1])


@dataclass(frozen=True)
class BaseReference:
    """The posture the model knows: the campaign's mean base orientation in ``world``."""

    quaternion_xyzw: tuple[float, float, float, float]
    samples: int

    @property
    def tilt_deg(self) -> float:
        """The reference's tilt from the world's up axis, degrees."""
        return tilt_deg(self.quaternion_xyzw)

    @classmethod
    def from_samples(cls, quaternions_xyzw: np.ndarray) -> BaseReference:
        """The mean of base orientation samples (n, 4)."""
        q = np.asarray(quaternions_xyzw, dtype=float).reshape(-1, 4)
        return cls(tuple(mean_quaternion(q).tolist()), len(q))

    @classmethod
    def combine(cls, references: list[BaseReference]) -> BaseReference:
        """One reference of several campaigns' ones, each weighted by its samples."""
        q = np.array([r.quaternion_xyzw for r in references])
        weights = np.array([r.samples for r in references], dtype=float)
        return cls(tuple(mean_quaternion(q, weights).tolist()), int(weights.sum()))

    def to_meta(self) -> dict[str, Any]:
        """The model file's ``base_orientation`` entry (JSON)."""
        return {
            "quaternion_xyzw": [round(v, 9) for v in self.quaternion_xyzw],
            "tilt_deg": round(self.tilt_deg, 3),
            "samples": self.samples,
        }

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any] | None) -> BaseReference | None:
        """Read ``to_meta``'s entry; None when there is none (a model without a reference)."""
        if not meta:
            return None
        q = np.asarray(meta.get("quaternion_xyzw", ()), dtype=float)
        if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) < 1e-6:
            raise ConfigError(
                f"the model's base_orientation {meta!r} has no unit quaternion_xyzw: "
                "retrain the model with softarm_train"
            )
        return cls(tuple(quat_normalize(q).tolist()), int(meta.get("samples", 0)))


class PostureState(enum.Enum):
    """What the monitor says of the posture."""

    NONE = "no base pose yet"
    STALE = "base pose stale"
    OK = "posture ok"
    WARN = "posture beyond warning"
    LIMIT = "posture beyond limit"


@dataclass(frozen=True)
class PostureReading:
    """One judgement: the state, the base's tilt and its angle from the reference, deg."""

    state: PostureState
    tilt_deg: float = math.nan
    angle_deg: float = math.nan

    @property
    def level(self) -> Level:
        """ERROR beyond the limit; WARN beyond the warning or when the posture is unknown."""
        if self.state is PostureState.LIMIT:
            return Level.ERROR
        return Level.OK if self.state is PostureState.OK else Level.WARN

    def values(self) -> dict[str, object]:
        """The reading's key-values for ``/diagnostics``."""
        return {
            "posture": self.state.name,
            "base_tilt_deg": round(self.tilt_deg, 2),
            "posture_angle_deg": round(self.angle_deg, 2),
        }

    def health(self, action: str, held: bool = False) -> Health:
        """The reading on ``/diagnostics``.

        ``action`` is what happens beyond the limit; ``held``: commands are held for it.
        """
        message = self.state.value
        if math.isfinite(self.angle_deg):
            message += f": {self.angle_deg:.1f} deg from the reference"
        if self.state is PostureState.LIMIT:
            message += f" ({action})"
        if held:
            message += "; commands held until it is back below the warning"
        return Health(self.level, message, {**self.values(), "commands_held": held})


class PostureMonitor:
    """Judges the base orientation against a reference: OK, WARN, LIMIT, NONE or STALE.

    Without a reference the first base pose becomes it (``reference_from_start``).
    ``events`` after each ``judge`` hold what changed, once per episode: a line for the
    log with the angle when the posture goes beyond the warning or the limit, and when
    it is back.
    """

    def __init__(
        self,
        warn_deg: float,
        limit_deg: float,
        stale_s: float,
        reference: BaseReference | None = None,
    ) -> None:
        if not 0.0 < warn_deg < limit_deg:
            raise ConfigError(
                f"posture_warn_deg {warn_deg} must be above 0 and below posture_limit_deg "
                f"{limit_deg}: lower the warning or raise the limit"
            )
        self.warn_deg = warn_deg
        self.limit_deg = limit_deg
        self.stale_s = stale_s
        self.reference = reference
        #: True when the reference is the base's orientation at the start of the run.
        self.reference_from_start = False
        #: Beyond the limit, and not yet back below the warning.
        self.blocked = False
        self._orientation: tuple[float, ...] | None = None
        self._received_ns = 0
        #: The latest judgement.
        self.reading = PostureReading(PostureState.NONE)
        self.events: list[str] = []

    def on_base(self, orientation_xyzw: Sequence[float], received_ns: int) -> None:
        """Keep the latest base orientation (the first is the reference when there is none)."""
        q = [float(c) for c in orientation_xyzw]
        if len(q) != 4 or not all(math.isfinite(c) for c in q) or sum(c * c for c in q) < 1e-12:
            return  # an occluded or invalid sample says nothing of the posture
        self._orientation = unit(q)
        self._received_ns = received_ns
        if self.reference is None:
            self.reference = BaseReference(self._orientation, 1)
            self.reference_from_start = True

    def judge(self, now_ns: int) -> PostureReading:
        """The posture at ``now_ns`` (node clock); fills ``events`` with what changed."""
        self.events = []
        if self._orientation is None or self.reference is None:
            reading = PostureReading(PostureState.NONE)
        else:
            tilt = tilt_deg(self._orientation)
            angle = angle_between_deg(self._orientation, self.reference.quaternion_xyzw)
            if now_ns - self._received_ns > self.stale_s * 1e9:
                reading = PostureReading(PostureState.STALE, tilt, angle)
            elif angle > self.limit_deg:
                reading = PostureReading(PostureState.LIMIT, tilt, angle)
            elif angle > self.warn_deg:
                reading = PostureReading(PostureState.WARN, tilt, angle)
            else:
                reading = PostureReading(PostureState.OK, tilt, angle)
        self._note(reading)
        return reading

    def _note(self, reading: PostureReading) -> None:
        state, before = reading.state, self.reading.state
        self.reading = reading
        if state is PostureState.LIMIT:
            self.blocked = True
        elif state is PostureState.OK:
            self.blocked = False
        if state is before:
            return
        angle = f"{reading.angle_deg:.1f} deg from the reference (tilt {reading.tilt_deg:.1f} deg)"
        if state is PostureState.LIMIT:
            self.events.append(f"forearm posture {angle}: beyond the limit {self.limit_deg} deg")
        elif state is PostureState.WARN and before is not PostureState.LIMIT:
            self.events.append(
                f"forearm posture {angle}: beyond the warning {self.warn_deg} deg; the model "
                "was trained in another posture, its accuracy drops"
            )
        elif state is PostureState.OK and before in (PostureState.WARN, PostureState.LIMIT):
            self.events.append(f"forearm posture back: {angle}")
        elif state is PostureState.STALE:
            self.events.append(
                f"no base pose in the last {self.stale_s} s: the posture is not watched"
            )
