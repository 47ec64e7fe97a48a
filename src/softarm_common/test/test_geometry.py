"""Quaternion and rigid-transform helpers against rotation matrices."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from rotations import quaternions, same_rotation, vectors

from softarm_common.geometry import (
    compose,
    cos,
    invert,
    matrix_to_quat,
    quat_conjugate,
    quat_from_rotation_vector,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_to_matrix,
    sinc,
    sqrt,
)


def test_rotation_vectors_agree_with_rodrigues() -> None:
    rng = np.random.default_rng(3)
    rotvec = rng.normal(size=(5, 3))
    q = quat_from_rotation_vector(rotvec)
    v = rng.normal(size=(5, 3))
    for i in range(5):
        angle = np.linalg.norm(rotvec[i])
        axis = rotvec[i] / angle
        skew = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        matrix = np.eye(3) + np.sin(angle) * skew + (1 - np.cos(angle)) * skew @ skew
        np.testing.assert_allclose(quat_rotate(q[i], v[i]), matrix @ v[i], atol=1e-12)
    both = quat_multiply(q[0], q[1])
    np.testing.assert_allclose(
        quat_rotate(both, v[2]), quat_rotate(q[0], quat_rotate(q[1], v[2])), atol=1e-12
    )
    # Batched and one-at-a-time agree.
    np.testing.assert_allclose(quat_rotate(q, v)[4], quat_rotate(q[4], v[4]), atol=0)


@settings(max_examples=60, deadline=None)
@given(quaternions, quaternions, vectors)
def test_quaternion_algebra_agrees_with_matrices(qa: list, qb: list, v: list) -> None:
    a = quat_normalize(qa)
    b = quat_normalize(qb)
    assert a[3] >= 0 and np.isclose(np.linalg.norm(a), 1.0)
    np.testing.assert_allclose(quat_rotate(a, v), quat_to_matrix(a) @ v, atol=1e-9)
    np.testing.assert_allclose(
        quat_to_matrix(quat_multiply(a, b)), quat_to_matrix(a) @ quat_to_matrix(b), atol=1e-9
    )
    np.testing.assert_allclose(quat_to_matrix(quat_conjugate(a)), quat_to_matrix(a).T, atol=1e-9)
    assert same_rotation(matrix_to_quat(quat_to_matrix(a)), a)


@settings(max_examples=40, deadline=None)
@given(vectors, quaternions, vectors)
def test_compose_and_invert(p: list, q: list, point: list) -> None:
    position, orientation = np.asarray(p, dtype=float), quat_normalize(q)
    back_p, back_q = compose(position, orientation, *invert(position, orientation))
    np.testing.assert_allclose(back_p, 0, atol=1e-9)
    assert same_rotation(back_q, np.array([0, 0, 0, 1.0]))
    moved = quat_rotate(orientation, point) + position
    np.testing.assert_allclose(quat_to_matrix(orientation) @ point + position, moved, atol=1e-9)


def test_one_pose_and_a_batch_of_one_give_a_batch_row_bit_for_bit() -> None:
    # One pose, or a batch of one, is computed on Python floats; a batch on arrays. The
    # same formula in the same order: the simulated arm's figures may not move by an ulp.
    rng = np.random.default_rng(4)
    q = rng.normal(size=(3, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    b, v = rng.normal(size=(3, 4)), rng.normal(size=(3, 3))
    for single in (lambda x: x[0], lambda x: x[:1], lambda x: x[None, :1]):
        rotated = quat_rotate(single(q), single(v))
        multiplied = quat_multiply(single(q), single(b))
        assert rotated.shape == single(v).shape and multiplied.shape == single(b).shape
        assert np.array_equal(rotated.reshape(-1), quat_rotate(q, v)[0])
        assert np.array_equal(multiplied.reshape(-1), quat_multiply(q, b)[0])
    # A batch of rotations of one vector broadcasts as before.
    assert quat_rotate(q, v[0]).shape == (3, 3)
    assert np.array_equal(quat_rotate(q, v[0])[1], quat_rotate(q[1], v[0]))


def test_float_elementary_functions_give_numpys_bits() -> None:
    # A float keeps to math's functions and an array to numpy's: the two paths of the
    # component algebra agree to the bit only while these do (checked on this machine).
    x = np.concatenate([[0.0, -0.0, 1e-300], np.random.default_rng(5).uniform(-4, 4, 5000)])
    for ours, numpy_own in ((sinc, np.sinc), (cos, np.cos), (sqrt, np.sqrt)):
        values = np.abs(x) if ours is sqrt else x
        floats = np.array([ours(float(value)) for value in values])
        assert all(isinstance(ours(float(value)), float) for value in values[:5])
        assert np.array_equal(floats, numpy_own(values)), ours.__name__
        assert np.array_equal(ours(values), numpy_own(values))


def test_one_rotation_vector_and_a_batch_give_the_same_quaternion() -> None:
    rotvec = np.vstack([np.zeros(3), np.random.default_rng(6).normal(size=(4, 3))])
    batch = quat_from_rotation_vector(rotvec)
    assert batch.shape == (5, 4)
    np.testing.assert_array_equal(batch[0], [0, 0, 0, 1])
    for i in range(5):
        assert np.array_equal(quat_from_rotation_vector(rotvec[i]), batch[i])
        assert quat_from_rotation_vector(rotvec[i : i + 1]).shape == (1, 4)
    np.testing.assert_allclose(np.linalg.norm(batch, axis=-1), 1, atol=1e-15)
