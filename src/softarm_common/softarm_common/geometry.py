"""Quaternions and rigid transforms, vectorised over leading axes, without ROS.

Quaternions are ``(x, y, z, w)`` (VRPN's and ROS's order). A pose ``(position,
orientation)`` maps points of its child frame into its parent frame:
``p_parent = R p_child + t``. Inputs may be any array-likes; the functions that take
``(..., 4)`` quaternions or ``(..., 3)`` vectors work on one or on a batch alike.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def _parts(a: np.ndarray) -> tuple[list, tuple[int, ...] | None]:
    """The last-axis components of ``a``, and the result's leading shape.

    One vector or quaternion (the mocap's case, hundreds of times a second), or a batch
    of one (the simulated arm's), comes as Python floats: numpy's per-operation cost on
    0-d arrays would be most of the work. The leading shape is then the one the result
    takes (``()`` for one vector); None means a batch, whose components are arrays.
    """
    if a.size == a.shape[-1]:
        return a.reshape(-1).tolist(), a.shape[:-1]
    return [a[..., i] for i in range(a.shape[-1])], None


def _components(a: np.ndarray, b: np.ndarray) -> tuple[list, list, tuple[int, ...] | None]:
    """The components of ``a`` and ``b`` (``_parts``), and the result's leading shape.

    Floats only when both are single: one vector against a batch broadcasts as arrays.
    """
    if a.size == a.shape[-1] and b.size == b.shape[-1]:
        (a_parts, a_lead), (b_parts, b_lead) = _parts(a), _parts(b)
        return a_parts, b_parts, a_lead if a.ndim >= b.ndim else b_lead
    return [a[..., i] for i in range(a.shape[-1])], [b[..., i] for i in range(b.shape[-1])], None


def _join(parts: tuple, lead: tuple[int, ...] | None) -> np.ndarray:
    if lead is None:
        return np.stack(parts, axis=-1)
    return np.array(parts).reshape(*lead, len(parts))


# The algebra on components: each argument is a sequence of components, each one a
# float or an array of them, so one formula serves a single pose and a batch alike.
# The elementary functions below keep a float a float (``math``'s, which give the
# same bits as numpy's here: tested) and take arrays to numpy.

_EPS = float(np.finfo(float).eps)


def sinc(x: float | np.ndarray) -> float | np.ndarray:
    """``sin(pi x) / (pi x)``, 1 at 0: numpy's ``sinc``, with a float kept a float."""
    if isinstance(x, float):
        y = math.pi * x
        if y == 0.0:
            y = _EPS
        return math.sin(y) / y
    return np.sinc(x)


def cos(x: float | np.ndarray) -> float | np.ndarray:
    """Cosine of a float (a float) or of an array."""
    return math.cos(x) if isinstance(x, float) else np.cos(x)


def sqrt(x: float | np.ndarray) -> float | np.ndarray:
    """Square root of a float (a float) or of an array."""
    return math.sqrt(x) if isinstance(x, float) else np.sqrt(x)


def dot(a: Sequence, b: Sequence) -> float | np.ndarray:
    """Dot product of two 3-vectors given as components."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def hamilton(a: Sequence, b: Sequence) -> tuple:
    """Components of the Hamilton product ``a * b`` of quaternions (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def cross(a: Sequence, b: Sequence) -> tuple:
    """Components of the cross product of 3-vectors ``a`` and ``b``."""
    ax, ay, az = a
    bx, by, bz = b
    return (ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx)


def rotate(q: Sequence, v: Sequence) -> tuple:
    """Components of 3-vector ``v`` rotated by unit quaternion ``q`` (x, y, z, w)."""
    u, w = q[:3], q[3]
    t = tuple(2.0 * c for c in cross(u, v))
    tu = cross(u, t)
    return tuple(vi + w * ti + ci for vi, ti, ci in zip(v, t, tu, strict=True))


def from_rotation_vector(v: Sequence) -> tuple:
    """Components of the unit quaternion of rotation vector ``v`` (axis times angle, rad)."""
    angle = sqrt(dot(v, v))
    scale = 0.5 * sinc(angle / (2 * math.pi))
    return (*(scale * c for c in v), cos(angle / 2))


def conjugate(q: Sequence) -> tuple:
    """Components of the inverse of unit quaternion ``q`` (x, y, z, w)."""
    return (-q[0], -q[1], -q[2], q[3])


def unit(q: Sequence[float]) -> tuple[float, ...]:
    """One quaternion (x, y, z, w) of floats scaled to unit length, with w >= 0."""
    x, y, z, w = q
    scale = 1.0 / math.sqrt(x * x + y * y + z * z + w * w)
    if w < 0:
        scale = -scale
    return (x * scale, y * scale, z * scale, w * scale)


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions ``(..., 4)`` (apply ``b`` first, then ``a``)."""
    a_parts, b_parts, lead = _components(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    return _join(hamilton(a_parts, b_parts), lead)


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v`` (..., 3) by unit quaternions ``q`` (..., 4)."""
    q_parts, v_parts, lead = _components(np.asarray(q, dtype=float), np.asarray(v, dtype=float))
    return _join(rotate(q_parts, v_parts), lead)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """The inverse of unit quaternions ``q`` (..., 4)."""
    return np.asarray(q, dtype=float) * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Return quaternion ``q`` (4,) scaled to unit length, with w >= 0 (of the two equal ones)."""
    q = np.asarray(q, dtype=float)
    unit = q / math.sqrt(float(q @ q))
    return -unit if unit[3] < 0 else unit


def quat_from_rotation_vector(rotvec: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) of rotation vectors (..., 3) (axis times angle, rad)."""
    parts, lead = _parts(np.asarray(rotvec, dtype=float))
    return _join(from_rotation_vector(parts), lead)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """The 3x3 rotation matrix of unit quaternion ``q`` (4,)."""
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """The unit quaternion (x, y, z, w) of rotation matrix ``m`` (Shepperd's method)."""
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    return quat_normalize(np.array(q))


def compose(
    position_a: np.ndarray,
    orientation_a: np.ndarray,
    position_b: np.ndarray,
    orientation_b: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Pose of frame b given in frame a, expressed in a's parent: ``T_a * T_b``."""
    return (
        position_a + quat_rotate(orientation_a, position_b),
        quat_multiply(orientation_a, orientation_b),
    )


def invert(position: np.ndarray, orientation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The transform from parent back to child of the pose ``(position, orientation)``."""
    conjugate = quat_conjugate(orientation)
    return -quat_rotate(conjugate, position), conjugate
