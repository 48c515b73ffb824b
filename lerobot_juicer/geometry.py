"""Rotations and poses used across the package: the one 6-D rotation convention, quaternions, 4x4 poses.

Conventions (fixed for the whole package):
- quaternions are MuJoCo's (w, x, y, z), unit norm, canonicalised to w >= 0 where a unique value is needed;
- the 6-D rotation is the first two *columns* of the rotation matrix, ``[R[:, 0], R[:, 1]]``, decoded by
  Gram-Schmidt (Zhou et al. 2019); it works on any leading batch shape;
- a pose is a 4x4 homogeneous matrix ``T`` with ``T[:3, :3] = R`` and ``T[:3, 3] = p``.
"""

from __future__ import annotations

import numpy as np


def mat_to_rot6d(rot: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 6): first column then second column."""
    rot = np.asarray(rot)
    return np.concatenate([rot[..., :, 0], rot[..., :, 1]], axis=-1)


def rot6d_to_mat(rot6d: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt. Raises ValueError for degenerate (zero/parallel) input."""
    rot6d = np.asarray(rot6d, dtype=np.float64)
    a1, a2 = rot6d[..., 0:3], rot6d[..., 3:6]
    n1 = np.linalg.norm(a1, axis=-1, keepdims=True)
    if np.any(n1 < 1e-8):
        raise ValueError(f"6-D rotation has a zero first column: {rot6d.tolist()}")
    b1 = a1 / n1
    b2 = a2 - np.sum(b1 * a2, axis=-1, keepdims=True) * b1
    n2 = np.linalg.norm(b2, axis=-1, keepdims=True)
    if np.any(n2 < 1e-8):
        raise ValueError(f"6-D rotation has parallel columns: {rot6d.tolist()}")
    b2 = b2 / n2
    b3 = np.cross(b1, b2)
    return np.stack([b1, b2, b3], axis=-1)


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """(..., 4) wxyz -> (..., 3, 3)."""
    q = np.asarray(quat, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


def mat_to_quat(rot: np.ndarray) -> np.ndarray:
    """(3, 3) -> wxyz with w >= 0 (Shepperd's method, numerically safe for all rotations)."""
    m = np.asarray(rot, dtype=np.float64)
    tr = np.trace(m)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def axis_angle_to_mat(axis, angle: float) -> np.ndarray:
    """Rodrigues: rotation of `angle` radians about `axis`."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def rot_x(angle: float) -> np.ndarray:
    return axis_angle_to_mat([1, 0, 0], angle)


def rot_y(angle: float) -> np.ndarray:
    return axis_angle_to_mat([0, 1, 0], angle)


def rot_z(angle: float) -> np.ndarray:
    return axis_angle_to_mat([0, 0, 1], angle)


def rotation_error_vec(rot_target: np.ndarray, rot_current: np.ndarray) -> np.ndarray:
    """Axis-angle vector (world frame) that rotates `rot_current` onto `rot_target`."""
    r = rot_target @ rot_current.T
    cos = np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)
    angle = np.arccos(cos)
    if angle < 1e-9:
        return np.zeros(3)
    if np.pi - angle < 1e-6:  # 180 degrees: axis from the symmetric part
        axis = np.sqrt(np.maximum((np.diag(r) + 1) / 2, 0))
        i = int(np.argmax(axis))
        axis = r[:, i] + np.eye(3)[i]
        return axis / np.linalg.norm(axis) * angle
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / (2 * np.sin(angle))
    return w * angle


def slerp_mat(rot_a: np.ndarray, rot_b: np.ndarray, t: float) -> np.ndarray:
    """Rotation a fraction `t` of the way from `rot_a` to `rot_b` along the geodesic."""
    w = rotation_error_vec(rot_b, rot_a)
    angle = np.linalg.norm(w)
    if angle < 1e-12:
        return rot_a.copy()
    return axis_angle_to_mat(w / angle, angle * t) @ rot_a


def make_pose(pos, rot=None) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = pos
    if rot is not None:
        t[:3, :3] = rot
    return t


def inv_pose(pose: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = pose[:3, :3].T
    out[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return out


def pose_from_pos_quat(pos, quat) -> np.ndarray:
    return make_pose(pos, quat_to_mat(quat))


def yaw_of(rot: np.ndarray) -> float:
    """Heading of the rotated x axis in the horizontal plane (radians)."""
    return float(np.arctan2(rot[1, 0], rot[0, 0]))


def wrap_angle(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi
