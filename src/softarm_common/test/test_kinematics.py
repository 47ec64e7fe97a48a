"""Constant-curvature kinematics against closed forms."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from softarm_common.geometry import quat_rotate
from softarm_common.kinematics import (
    arc,
    arm_curvatures,
    chain,
    curvature_from_lengths,
    lengths_from_curvature,
    ring_directions,
    segment_transform,
    tip_from_curvatures,
    tip_from_lengths,
)

L = 0.15
R = 0.02
curvature = st.floats(0.01, 12.0)
plane = st.floats(-np.pi, np.pi)


@settings(max_examples=60, deadline=None)
@given(curvature, plane)
def test_an_arc_tip_matches_the_closed_form(k: float, phi: float) -> None:
    position, orientation = segment_transform(np.array([k * np.cos(phi), k * np.sin(phi)]), L)
    radial = (1 - np.cos(k * L)) / k
    np.testing.assert_allclose(
        position, [radial * np.cos(phi), radial * np.sin(phi), np.sin(k * L) / k], atol=1e-12
    )
    # The tip's z axis is the arc's tangent at its end.
    tangent = quat_rotate(orientation, np.array([0.0, 0.0, 1.0]))
    expected = [np.sin(k * L) * np.cos(phi), np.sin(k * L) * np.sin(phi), np.cos(k * L)]
    np.testing.assert_allclose(tangent, expected, atol=1e-12)
    assert np.isclose(np.linalg.norm(orientation), 1.0)


@settings(max_examples=60, deadline=None)
@given(curvature, plane)
def test_two_equal_segments_equal_one_arc_of_twice_the_length(k: float, phi: float) -> None:
    bend = np.array([k * np.cos(phi), k * np.sin(phi)])
    position, orientation = tip_from_curvatures(np.stack((bend, bend)), L)
    arc_position, arc_orientation = segment_transform(bend, 2 * L)
    np.testing.assert_allclose(position, arc_position, atol=1e-12)
    np.testing.assert_allclose(orientation, arc_orientation, atol=1e-12)


def test_a_straight_arm_ends_at_twice_the_segment_length() -> None:
    position, orientation = tip_from_lengths(np.full(6, L), L, R)
    np.testing.assert_allclose(position, [0.0, 0.0, 2 * L], atol=1e-12)
    np.testing.assert_allclose(orientation, [0.0, 0.0, 0.0, 1.0], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-0.02, 0.02), min_size=6, max_size=6),
    st.floats(-0.03, 0.03),
    st.floats(-0.03, 0.03),
)
def test_common_mode_length_does_not_bend_a_segment(
    lengths: list[float], common_1: float, common_2: float
) -> None:
    base = L + np.array(lengths)
    shifted = base + np.array([common_1] * 3 + [common_2] * 3)
    for a, b in zip(tip_from_lengths(base, L, R), tip_from_lengths(shifted, L, R), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    equal = curvature_from_lengths(np.full(3, L + common_1), L, R, ring_directions((0, 120, 240)))
    np.testing.assert_allclose(equal, [0.0, 0.0], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(curvature, plane, st.floats(0.0, 90.0))
def test_lengths_and_curvature_invert_each_other(k: float, phi: float, twist: float) -> None:
    directions = ring_directions((0, 120, 240), twist)
    bend = np.array([k * np.cos(phi), k * np.sin(phi)])
    lengths = lengths_from_curvature(bend, L, R, directions)
    np.testing.assert_allclose(curvature_from_lengths(lengths, L, R, directions), bend, atol=1e-9)
    # The actuator facing the bend is the shortest: it lies on the inside (when two
    # face it equally, at a bend exactly between them, both are).
    facing = directions @ bend
    assert np.isclose(facing[np.argmin(lengths)], facing.max(), rtol=0, atol=1e-12 * k + 1e-15)


def test_an_elongated_actuator_bends_the_segment_away_from_itself() -> None:
    lengths = np.full(6, L)
    lengths[0] += 0.01  # s1_a, at angle 0 (+x)
    position, _ = tip_from_lengths(lengths, L, R)
    assert position[0] < -0.01 and abs(position[1]) < 1e-12


def test_segments_of_different_lengths_and_a_tool() -> None:
    lengths = (0.14, 0.10)
    position, _ = tip_from_lengths(np.array([0.14] * 3 + [0.10] * 3), lengths, R)
    np.testing.assert_allclose(position, [0.0, 0.0, 0.24], atol=1e-12)
    # Bent: the tip is segment 2's arc composed onto segment 1's, then the tool.
    rest = np.array([0.14] * 3 + [0.10] * 3)
    bent = rest + np.array([0.004, -0.002, -0.002, 0.0, 0.003, -0.003])
    rings = ((0.0, 120.0, 240.0), (30.0, 150.0, 270.0))
    curvatures = arm_curvatures(bent, lengths, (0.02, 0.015), rings)
    first = curvature_from_lengths(bent[:3], 0.14, 0.02, ring_directions(rings[0]))
    second = curvature_from_lengths(bent[3:], 0.10, 0.015, ring_directions(rings[1]))
    np.testing.assert_allclose(curvatures, [first, second], atol=1e-12)
    p1, q1 = segment_transform(first, 0.14)
    p2, _ = segment_transform(second, 0.10)
    tip, tip_q = tip_from_lengths(bent, lengths, (0.02, 0.015), rings, tool_length_m=0.03)
    end = p1 + quat_rotate(q1, p2)
    axis = quat_rotate(tip_q, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(tip, end + 0.03 * axis, atol=1e-12)


def test_an_arc_on_floats_is_a_row_of_the_batch_bit_for_bit() -> None:
    # The simulated arm's batch of one runs on floats, a batch on arrays.
    curvature = np.vstack([np.zeros(2), np.random.default_rng(7).normal(0, 8, (50, 2))])
    position, orientation = segment_transform(curvature, 0.14)
    for i, (kx, ky) in enumerate(curvature.tolist()):
        p, q = arc(kx, ky, 0.14)
        assert all(isinstance(c, float) for c in (*p, *q))
        assert np.array_equal(p, position[i]) and np.array_equal(q, orientation[i])
    first, second = arc(*curvature[1].tolist(), 0.14), arc(*curvature[2].tolist(), 0.10)
    p, q = chain(first, second)
    tip = tip_from_curvatures(curvature[1:3], np.array([0.14, 0.10]))
    np.testing.assert_allclose(p, tip[0], atol=1e-16)
    np.testing.assert_allclose(q, tip[1], atol=1e-16)
