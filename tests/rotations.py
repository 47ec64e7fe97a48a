"""Test helpers for rotations: hypothesis strategies and quaternion comparisons."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import strategies as st

#: Any non-degenerate quaternion (x, y, z, w), not yet normalized.
quaternions = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 0.1
)
#: Any 3-vector of moderate size.
vectors = st.lists(st.floats(-10, 10), min_size=3, max_size=3)


def axis_angle(axis: tuple[float, float, float], degrees: float) -> np.ndarray:
    """The unit quaternion turning ``degrees`` about ``axis``."""
    half = math.radians(degrees) / 2
    unit = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.array([*(unit * math.sin(half)), math.cos(half)])


def same_rotation(a: np.ndarray, b: np.ndarray) -> bool:
    """True if unit quaternions ``a`` and ``b`` are one rotation (``q`` and ``-q`` alike)."""
    return abs(abs(float(np.dot(a, b))) - 1.0) < 1e-9
