"""Constant-curvature kinematics of the two-segment arm, vectorised over leading axes.

A segment is a fixed-length arc (the central SMA wire) of length ``L``. Its bending
is the curvature vector ``(kx, ky)`` in the segment's base frame: curvature
``k = |(kx, ky)|`` (1/m) towards the direction ``phi = atan2(ky, kx)``, so the tip of
a segment bent towards +x moves to ``x = (1 - cos kL) / k, z = sin(kL) / k``.

An actuator at angle ``theta`` about the axis, ``r`` off it, spans the arc at the
distance ``r cos(theta - phi)`` from the wire towards the bend, so its length is
``l = L (1 - r k cos(theta - phi))``: an elongated actuator lies on the outside of
the bend. From three actuator lengths the curvature is the least-squares solution
``(kx, ky) = -2 / (3 L r) * sum_i l_i (cos theta_i, sin theta_i)``; the common-mode
part of the lengths drops out (the wire does not stretch), so equal elongation of
all three actuators does not bend the segment.

The two segments may differ: wherever a function takes a segment length, offset
or ring for "the segments" it takes one value for both or one per segment (broadcast
over the segment axis). A rigid tool of ``tool_length_m`` may follow segment 2 along
its end's axis; the tip is then the tool's end.

Quaternions are ``(x, y, z, w)`` (``softarm_common.geometry``). The formulas use
``sinc`` so that a straight segment (``k = 0``) needs no special case. ``arc`` and
``chain`` are written on components (floats, or arrays of a batch), as the geometry's
algebra is, so one formula serves the simulated arm's batch of one and a batch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from softarm_common.geometry import compose, cos, hamilton, rotate, sinc, sqrt

#: One component of a vector or quaternion: a float, or an array over a batch.
Component = float | np.ndarray


def arc(kx: Component, ky: Component, length_m: Component) -> tuple[tuple, tuple]:
    """Components of the tip position and orientation of an arc of curvature ``(kx, ky)``.

    The pose is in the segment's base frame (see ``segment_transform``).
    """
    angle = sqrt(kx * kx + ky * ky) * length_m
    # (1 - cos a) / a**2 and sin(a) / a, both smooth through a = 0.
    half = sinc(angle / (2 * math.pi))
    bend = 0.5 * half * half * length_m * length_m
    scale = 0.5 * half * length_m
    return (
        (kx * bend, ky * bend, length_m * sinc(angle / math.pi)),
        (-ky * scale, kx * scale, 0.0 * angle, cos(angle / 2)),
    )


def chain(first: tuple[tuple, tuple], second: tuple[tuple, tuple]) -> tuple[tuple, tuple]:
    """Components of pose ``second`` (given in ``first``'s frame) in ``first``'s parent."""
    (p, q), (p2, q2) = first, second
    return tuple(a + b for a, b in zip(p, rotate(q, p2), strict=True)), hamilton(q, q2)


def segment_transform(
    curvature: np.ndarray, length_m: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Tip position (..., 3) and orientation (..., 4) of arcs with curvature (..., 2).

    The pose is in the segment's base frame, z along the unbent segment; the bending
    rotation is about the axis ``(-sin phi, cos phi, 0)`` by ``k L`` (no torsion).
    ``length_m`` is a number or an array that broadcasts against ``curvature[..., 0]``.
    """
    position, orientation = arc(curvature[..., 0], curvature[..., 1], length_m)
    return np.stack(position, axis=-1), np.stack(orientation, axis=-1)


def ring_directions(angles_deg: Sequence[float], twist_deg: float = 0.0) -> np.ndarray:
    """Unit vectors (3, 2) towards actuators a, b, c in the segment's base frame."""
    theta = np.radians(np.asarray(angles_deg, dtype=float) + twist_deg)
    return np.stack((np.cos(theta), np.sin(theta)), axis=-1)


def curvature_from_lengths(
    lengths_m: np.ndarray,
    length_m: float | np.ndarray,
    offset_m: float | np.ndarray,
    directions: np.ndarray,
) -> np.ndarray:
    """Curvature vectors (..., 2) of segments whose three actuators have ``lengths_m``.

    ``directions`` (3, 2) are the actuators' unit directions (``ring_directions``). The
    result is the least-squares fit of ``l_i = L (1 - r k . d_i)``: common-mode length
    changes cancel. ``length_m`` and ``offset_m`` broadcast against the result.
    """
    return (-2.0 / (3.0 * length_m * offset_m)) * (lengths_m @ directions)


def lengths_from_curvature(
    curvature: np.ndarray, length_m: float, offset_m: float, directions: np.ndarray
) -> np.ndarray:
    """Actuator lengths (..., 3) of a fixed-length segment bent with ``curvature`` (..., 2)."""
    return length_m * (1.0 - offset_m * (curvature @ directions.T))


def tip_from_curvatures(
    curvatures: np.ndarray,
    length_m: float | np.ndarray,
    tool_length_m: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Arm tip pose in ``softarm_base`` from both segments' curvatures (..., 2, 2).

    Each segment's curvature is in its own base frame: segment 1's is ``softarm_base``,
    segment 2's is the tip frame of segment 1 (no torsion between them). ``length_m``
    is one length for both segments or one per segment (2,); a tool of
    ``tool_length_m`` continues straight from segment 2's end.
    """
    position, orientation = segment_transform(curvatures, length_m)
    tip = compose(
        position[..., 0, :], orientation[..., 0, :], position[..., 1, :], orientation[..., 1, :]
    )
    if tool_length_m == 0:
        return tip
    return compose(*tip, np.array([0.0, 0.0, float(tool_length_m)]), np.array([0, 0, 0, 1.0]))


def per_segment(value: float | Sequence[float]) -> np.ndarray:
    """One value for both segments, or one per segment, as an array (2,)."""
    return np.broadcast_to(np.asarray(value, dtype=float), (2,)).copy()


def arm_rings(angles_deg: Sequence[Sequence[float]]) -> np.ndarray:
    """Both segments' actuator directions (2, 3, 2) from their angles ((a, b, c), (a, b, c))."""
    return np.stack([ring_directions(segment) for segment in angles_deg])


def arm_curvatures(
    lengths_m: np.ndarray,
    segment_lengths_m: float | Sequence[float],
    offsets_m: float | Sequence[float],
    angles_deg: Sequence[Sequence[float]] = ((0.0, 120.0, 240.0), (0.0, 120.0, 240.0)),
) -> np.ndarray:
    """Both segments' curvatures (..., 2, 2) from six actuator lengths (..., 6).

    Per segment (segment 1, segment 2; a number: both alike): its wire length, its
    actuators' offset, and the angles of its actuators a, b, c about its axis.
    """
    lengths = np.asarray(lengths_m, dtype=float).reshape(*np.shape(lengths_m)[:-1], 2, 3)
    return curvature_from_lengths(
        lengths[..., None, :],
        per_segment(segment_lengths_m)[:, None, None],
        per_segment(offsets_m)[:, None, None],
        arm_rings(angles_deg),
    )[..., 0, :]


def tip_from_lengths(
    lengths_m: np.ndarray,
    segment_lengths_m: float | Sequence[float],
    offsets_m: float | Sequence[float],
    angles_deg: Sequence[Sequence[float]] = ((0.0, 120.0, 240.0), (0.0, 120.0, 240.0)),
    tool_length_m: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Arm tip pose (position (..., 3), orientation (..., 4)) from six actuator lengths.

    ``lengths_m`` (..., 6) in channel order; see ``arm_curvatures`` for the layout.
    """
    curvatures = arm_curvatures(lengths_m, segment_lengths_m, offsets_m, angles_deg)
    return tip_from_curvatures(curvatures, per_segment(segment_lengths_m), tool_length_m)
