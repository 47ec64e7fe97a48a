"""Poses and frames of the motion capture, without ROS.

Quaternions are ``(x, y, z, w)`` (VRPN's and ROS's order; the algebra is
``softarm_common.geometry``), positions metres once ``position_scale`` is
applied. A ``Pose`` maps points of its child frame into its parent frame:
``p_parent = R p_child + t``.

The mocap ``world`` frame here is always Z-up. XINGYING can be set to Y-up
(X right, Y up, Z towards the viewer); such poses are turned into Z-up by a
rotation of +90 degrees about X (Y becomes Z, Z becomes -Y). Only the world
axes change: each rigid body keeps its own body axes.

XINGYING reports lost tracking as a sentinel (999999.9999 in every field);
``invalid_reason`` tells such a pose, NaN, and zero or non-unit quaternions
apart from a usable one, so that no such pose is ever published.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from softarm_common.errors import ConfigError
from softarm_common.geometry import (
    compose,
    hamilton,
    invert,
    matrix_to_quat,
    quat_normalize,
    quat_to_matrix,
    rotate,
    unit,
)

#: Any coordinate at or above this (in the server's units) means lost tracking.
SENTINEL = 99999.0
#: How far a quaternion's norm may be from 1 and still count as a rotation.
UNIT_TOLERANCE = 1e-2
UP_AXES = ("y", "z")


class Pose(NamedTuple):
    """A rigid transform: ``position`` (3,) and unit ``orientation`` (x, y, z, w) (4,)."""

    position: np.ndarray
    orientation: np.ndarray

    @classmethod
    def of(cls, position: Sequence[float], orientation_xyzw: Sequence[float]) -> Pose:
        """Build a pose from any sequences; the quaternion is normalized."""
        return cls(
            np.asarray(position, dtype=float).reshape(3),
            quat_normalize(np.asarray(orientation_xyzw, dtype=float).reshape(4)),
        )

    @classmethod
    def identity(cls) -> Pose:
        """The transform that changes nothing."""
        return cls(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))

    def inverse(self) -> Pose:
        """The transform from parent back to child."""
        return Pose(*invert(self.position, self.orientation))

    def compose(self, child: Pose) -> Pose:
        """``self * child``: the pose of ``child``'s frame in ``self``'s parent frame."""
        position, orientation = compose(
            self.position, self.orientation, child.position, child.orientation
        )
        return Pose(position, quat_normalize(orientation))

    def transform(self, points: np.ndarray) -> np.ndarray:
        """Map points (..., 3) of the child frame into the parent frame."""
        return np.asarray(points, dtype=float) @ quat_to_matrix(self.orientation).T + self.position


#: World Y-up (XINGYING's other convention) to world Z-up: +90 degrees about X.
Y_UP_TO_Z_UP = Pose(np.zeros(3), np.array([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)]))


def invalid_reason(position: Sequence[float], orientation_xyzw: Sequence[float]) -> str | None:
    """Why a raw mocap pose is unusable (``"sentinel"``, ``"nan"``, ...), or None if usable.

    Checked in the server's own units, before any scaling: the sentinel is a
    raw value.
    """
    values = [*position, *orientation_xyzw]
    # The usual case in one pass: a sum of magnitudes below the sentinel is finite and
    # has no component at or above it (a NaN or an infinity makes the test false).
    if sum(map(abs, values)) < SENTINEL:
        norm = math.sqrt(sum(v * v for v in orientation_xyzw))
        return _quaternion_reason(norm)
    if any(not math.isfinite(v) for v in values):
        return "nan"
    if any(abs(v) >= SENTINEL for v in values):
        return "sentinel"
    return _quaternion_reason(math.sqrt(sum(v * v for v in orientation_xyzw)))


def _quaternion_reason(norm: float) -> str | None:
    """Why a quaternion of this norm is no rotation, or None."""
    if norm < UNIT_TOLERANCE:
        return "zero_quaternion"
    if abs(norm - 1.0) > UNIT_TOLERANCE:
        return "non_unit_quaternion"
    return None


@dataclass(frozen=True)
class WorldFrame:
    """How the server's poses become poses in the Z-up ``world`` frame, in metres.

    ``position_scale`` multiplies raw positions (1.0 for metres, 0.001 for mm);
    ``up_axis`` is the server's up axis, ``"y"`` or ``"z"``.
    """

    position_scale: float = 1.0
    up_axis: str = "z"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.position_scale) and self.position_scale > 0):
            raise ConfigError(f"position_scale must be positive, got {self.position_scale}")
        if self.up_axis not in UP_AXES:
            raise ConfigError(f"up_axis must be 'y' or 'z', got {self.up_axis!r}")

    def world_pose(self, position: Sequence[float], orientation_xyzw: Sequence[float]) -> Pose:
        """The world pose of a raw server pose (check ``invalid_reason`` first).

        On Python floats, as ``Y_UP_TO_Z_UP.compose(Pose.of(...))`` computes it: one
        pose hundreds of times a second, where numpy's per-call cost would dominate.
        """
        scale = self.position_scale
        p = [float(c) * scale for c in position]
        q = unit([float(c) for c in orientation_xyzw])
        if self.up_axis == "y":
            p, q = rotate(_Y_UP_Q, p), unit(hamilton(_Y_UP_Q, q))
        return Pose(np.array(p), np.array(q))


#: ``Y_UP_TO_Z_UP``'s rotation as floats.
_Y_UP_Q = tuple(Y_UP_TO_Z_UP.orientation.tolist())


def tip_in_base(base_world: Pose, tip_world: Pose) -> Pose:
    """The tip's pose in ``softarm_base``, from both bodies' world poses.

    ``base_world.inverse().compose(tip_world)``, on Python floats (see ``world_pose``).
    """
    bx, by, bz, bw = base_world.orientation.tolist()
    inverse = (-bx, -by, -bz, bw)
    offset = (tip_world.position - base_world.position).tolist()
    position = rotate(inverse, offset)
    orientation = unit(hamilton(inverse, tip_world.orientation.tolist()))
    return Pose(np.array(position), np.array(orientation))


def fit_rigid(layout: np.ndarray, observed: np.ndarray) -> tuple[Pose, float]:
    """Fit the pose that maps a body's marker ``layout`` onto ``observed`` markers (Kabsch).

    Both are (n, 3), n >= 3 markers not all on one line, in the same order.
    Returns the pose (body frame in the observed frame) and the RMS residual.
    """
    layout = np.asarray(layout, dtype=float)
    observed = np.asarray(observed, dtype=float)
    if layout.shape != observed.shape or layout.ndim != 2 or layout.shape[1] != 3:
        raise ValueError(f"layout {layout.shape} and observed {observed.shape} must be (n, 3)")
    if layout.shape[0] < 3:
        raise ValueError(f"a rigid body needs at least 3 markers, got {layout.shape[0]}")
    layout_mean = layout.mean(axis=0)
    observed_mean = observed.mean(axis=0)
    covariance = (observed - observed_mean).T @ (layout - layout_mean)
    u, singular, vt = np.linalg.svd(covariance)
    if singular[1] < 1e-12 * max(singular[0], 1e-300):
        raise ValueError("markers are collinear: the body's orientation is undefined")
    sign = np.sign(np.linalg.det(u @ vt)) or 1.0
    rotation = u @ np.diag([1.0, 1.0, sign]) @ vt
    translation = observed_mean - rotation @ layout_mean
    residual = observed - (layout @ rotation.T + translation)
    rms = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    return Pose(translation, matrix_to_quat(rotation)), rms
