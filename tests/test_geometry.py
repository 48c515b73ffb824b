import numpy as np
import pytest

from lerobot_juicer.geometry import (
    mat_to_quat, mat_to_rot6d, quat_to_mat, rot6d_to_mat, rot_x, rot_z, rotation_error_vec, slerp_mat,
)


def random_rotations(n, seed=0):
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return quat_to_mat(q / np.linalg.norm(q, axis=1, keepdims=True))


def test_rot6d_round_trip_is_exact_and_uses_columns():
    rots = random_rotations(50)
    r6 = mat_to_rot6d(rots)
    assert r6.shape == (50, 6)
    np.testing.assert_allclose(r6[:, :3], rots[:, :, 0])  # first column, then second column
    np.testing.assert_allclose(rot6d_to_mat(r6), rots, atol=1e-12)


def test_rot6d_decoding_orthonormalises_noisy_input():
    r = rot6d_to_mat(mat_to_rot6d(rot_z(0.3)) + 0.05)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_rot6d_rejects_degenerate_input():
    with pytest.raises(ValueError, match="zero"):
        rot6d_to_mat(np.zeros(6))
    with pytest.raises(ValueError, match="parallel"):
        rot6d_to_mat(np.array([1.0, 0, 0, 2.0, 0, 0]))


def test_quaternion_round_trip_canonical_sign():
    for rot in random_rotations(20, seed=1):
        q = mat_to_quat(rot)
        assert q[0] >= 0
        np.testing.assert_allclose(quat_to_mat(q), rot, atol=1e-12)


def test_rotation_error_and_slerp():
    a, b = rot_x(0.2), rot_x(0.2) @ rot_z(1.0)
    w = rotation_error_vec(b, a)
    assert np.linalg.norm(w) == pytest.approx(1.0)
    np.testing.assert_allclose(slerp_mat(a, b, 1.0), b, atol=1e-12)
    half = slerp_mat(a, b, 0.5)
    assert np.linalg.norm(rotation_error_vec(half, a)) == pytest.approx(0.5)
