"""An object for the end effector to pick up, without ROS: attach, carry, release, fall.

``SimObject`` is one rigid object at a known place in ``softarm_base`` (metres). It
attaches when the true tip is within ``capture_radius_m`` of it while the end
effector is on, then moves rigidly with the tip (its offset and orientation fixed
in the tip's frame). When the effector goes off it falls straight down (along the
arm's ``gravity_direction``) to its rest height, at once: a fall of tens of
centimetres takes a fraction of a second, far less than one 3-s control period.
The rest height is measured along "up" (against gravity) in ``softarm_base``:
``rest`` ``pickup`` is the height it was picked up from (it lands on the table it
came from), ``table`` is ``table_height_m`` (a table plane at a known height).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from softarm_common.errors import ConfigError
from softarm_common.geometry import quat_conjugate, quat_multiply, quat_rotate

#: Where a released object comes to rest: its pick-up height, or a table plane.
REST_RULES = ("pickup", "table")


@dataclass(frozen=True)
class ObjectConfig:
    """The object; each field is a fake_hardware parameter ``object_<field>``."""

    #: Where the object starts, m, ``softarm_base``.
    position_m: tuple[float, float, float]
    #: How close the tip must come for the effector to take it, m.
    capture_radius_m: float = 0.02
    #: Where it lands when released: ``pickup`` height or the ``table`` plane.
    rest: str = "pickup"
    #: The table plane's height against gravity in ``softarm_base``, m (``rest`` table).
    table_height_m: float = 0.0

    def __post_init__(self) -> None:
        position = tuple(float(v) for v in self.position_m)
        if len(position) != 3 or not all(math.isfinite(v) for v in position):
            raise ConfigError(
                f"object_position_m {list(self.position_m)!r}: give x, y, z in metres in "
                "softarm_base (or [] for no object)"
            )
        object.__setattr__(self, "position_m", position)
        if not (math.isfinite(self.capture_radius_m) and self.capture_radius_m > 0):
            raise ConfigError(
                f"object_capture_radius_m must be positive, got {self.capture_radius_m}"
            )
        if self.rest not in REST_RULES:
            raise ConfigError(f"object_rest {self.rest!r}: use one of {', '.join(REST_RULES)}")
        if not math.isfinite(self.table_height_m):
            raise ConfigError(f"object_table_height_m must be finite, got {self.table_height_m}")


class SimObject:
    """The object's pose, and whether the end effector holds it."""

    def __init__(self, config: ObjectConfig, gravity_direction: Sequence[float]) -> None:
        gravity = np.asarray(gravity_direction, dtype=float)
        norm = float(np.linalg.norm(gravity))
        if gravity.shape != (3,) or not norm > 0:
            raise ConfigError(f"gravity_direction {list(gravity_direction)!r} has no direction")
        self.config = config
        self._up = -gravity / norm
        self.position_m = np.array(config.position_m, dtype=float)
        self.orientation_xyzw = np.array([0.0, 0.0, 0.0, 1.0])
        self.attached = False
        self._offset_in_tip = np.zeros(3)
        self._orientation_in_tip = np.array([0.0, 0.0, 0.0, 1.0])
        self._pickup_height_m = self.height_m
        #: Pick-ups and releases so far.
        self.pickups = 0
        self.drops = 0

    @property
    def height_m(self) -> float:
        """The object's height against gravity in ``softarm_base``, m."""
        return float(self.position_m @ self._up)

    def update(
        self, tip_position_m: np.ndarray, tip_orientation_xyzw: np.ndarray, effector_on: bool
    ) -> str:
        """Follow the tip and the effector at one instant; return what happened ('' if nothing)."""
        tip = np.asarray(tip_position_m, dtype=float)
        tip_q = np.asarray(tip_orientation_xyzw, dtype=float)
        if self.attached and effector_on:
            self._carry(tip, tip_q)
            return ""
        if self.attached:
            self.attached = False
            self.drops += 1
            self._fall()
            return f"object released at {_mm(self.position_m)} (fell to its rest height)"
        distance = float(np.linalg.norm(self.position_m - tip))
        if effector_on and distance <= self.config.capture_radius_m:
            self.attached = True
            self.pickups += 1
            self._pickup_height_m = self.height_m
            inverse = quat_conjugate(tip_q)
            self._offset_in_tip = quat_rotate(inverse, self.position_m - tip)
            self._orientation_in_tip = quat_multiply(inverse, self.orientation_xyzw)
            return (
                f"object picked up at {_mm(self.position_m)}, {distance * 1000:.1f} mm "
                "from the tip"
            )
        return ""

    def _carry(self, tip: np.ndarray, tip_q: np.ndarray) -> None:
        self.position_m = tip + quat_rotate(tip_q, self._offset_in_tip)
        self.orientation_xyzw = quat_multiply(tip_q, self._orientation_in_tip)

    def _fall(self) -> None:
        rest = (
            self._pickup_height_m if self.config.rest == "pickup" else self.config.table_height_m
        )
        self.position_m = self.position_m + (rest - self.height_m) * self._up


def _mm(position_m: np.ndarray) -> str:
    """A position in mm, for logs."""
    x, y, z = (float(v) * 1000 for v in position_m)
    return f"({x:.1f}, {y:.1f}, {z:.1f}) mm"
