"""Conversions between :class:`~common.messages.Pose` and numpy arrays, and small quaternion algebra.

Everyone who turns a wire pose into maths (twin, planner, executor) goes through
here, so the conventions are fixed in one place: quaternions are ``(w, x, y, z)``
Hamilton, as in MuJoCo and on the wire; homogeneous matrices are 4x4, column
vectors, ``T_parent_child``. Functions take and return numpy arrays (float64)
except the ``pose_*`` ones, which take and return :class:`Pose`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from common.messages import Pose, Quat, Vec3

__all__ = [
    "IDENTITY",
    "compose",
    "inverse",
    "matrix_to_pose",
    "matrix_to_quat",
    "pose_from_arrays",
    "pose_to_arrays",
    "pose_to_matrix",
    "quat_angle",
    "quat_conjugate",
    "quat_from_axis_angle",
    "quat_mul",
    "quat_normalise",
    "quat_rotate",
    "quat_to_matrix",
    "rotation_error",
    "slerp",
]

ArrayLike = Sequence[float] | np.ndarray

IDENTITY = Pose()
"""The identity transform (a frozen Struct, so safe as a default argument)."""


def quat_normalise(q: ArrayLike) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` (one sign for each rotation)."""
    q = np.asarray(q, dtype=float)
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"quaternion {q.tolist()} has no direction (norm {norm})")
    q = q / norm
    return -q if q[0] < 0 else q


def quat_mul(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """Hamilton product ``a * b``: rotate by ``b`` first, then by ``a``."""
    aw, ax, ay, az = np.asarray(a, dtype=float)
    bw, bx, by, bz = np.asarray(b, dtype=float)
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conjugate(q: ArrayLike) -> np.ndarray:
    """The inverse rotation of a unit quaternion."""
    w, x, y, z = np.asarray(q, dtype=float)
    return np.array([w, -x, -y, -z])


def quat_to_matrix(q: ArrayLike) -> np.ndarray:
    """3x3 rotation matrix of a (not necessarily unit) quaternion."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quat(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (``w >= 0``) of a 3x3 rotation matrix (Shepperd's method, stable near 180°)."""
    m = np.asarray(rotation, dtype=float)
    trace = np.trace(m)
    diagonal = np.diag(m)
    if trace >= diagonal.max():
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    else:
        i = int(np.argmax(diagonal))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, 0.0]
        q[0] = (m[k, j] - m[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (m[j, i] + m[i, j]) / s
        q[1 + k] = (m[k, i] + m[i, k]) / s
    return quat_normalise(q)


def quat_from_axis_angle(axis: ArrayLike, angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about ``axis`` (any length but zero)."""
    axis = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(axis)
    if norm < 1e-12:
        raise ValueError(f"rotation axis {axis.tolist()} has zero length")
    half = 0.5 * angle
    return np.concatenate([[np.cos(half)], np.sin(half) * axis / norm])


def quat_rotate(q: ArrayLike, v: ArrayLike) -> np.ndarray:
    """Vector ``v`` rotated by quaternion ``q``."""
    return quat_to_matrix(q) @ np.asarray(v, dtype=float)


def quat_angle(a: ArrayLike, b: ArrayLike) -> float:
    """Angle in radians (0..pi) of the rotation that takes ``a`` to ``b`` (atan2: exact near 0)."""
    relative = quat_mul(quat_conjugate(quat_normalise(a)), quat_normalise(b))
    return 2.0 * float(np.arctan2(np.linalg.norm(relative[1:]), abs(relative[0])))


def rotation_error(current: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle, world frame) that turns 3x3 ``current`` into ``target``."""
    q = matrix_to_quat(np.asarray(target) @ np.asarray(current).T)
    sin_half = np.linalg.norm(q[1:])
    if sin_half < 1e-12:
        return np.zeros(3)
    return 2.0 * np.arctan2(sin_half, q[0]) * q[1:] / sin_half


def pose_to_arrays(pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """``(position (3,), quaternion (4,) w,x,y,z)`` of a pose."""
    p, q = pose.position, pose.orientation
    return np.array([p.x, p.y, p.z]), np.array([q.w, q.x, q.y, q.z])


def pose_from_arrays(position: ArrayLike, quaternion: ArrayLike = (1.0, 0.0, 0.0, 0.0)) -> Pose:
    """A :class:`Pose` from a position (3,) and a quaternion (4,), normalised on the way."""
    x, y, z = (float(v) for v in np.asarray(position, dtype=float))
    w, qx, qy, qz = (float(v) for v in quat_normalise(quaternion))
    return Pose(position=Vec3(x, y, z), orientation=Quat(w, qx, qy, qz))


def pose_to_matrix(pose: Pose) -> np.ndarray:
    """4x4 homogeneous transform of a pose."""
    position, quaternion = pose_to_arrays(pose)
    matrix = np.eye(4)
    matrix[:3, :3] = quat_to_matrix(quaternion)
    matrix[:3, 3] = position
    return matrix


def matrix_to_pose(matrix: np.ndarray) -> Pose:
    """Pose of a 4x4 homogeneous transform (its rotation block must be orthonormal)."""
    matrix = np.asarray(matrix, dtype=float)
    if matrix.shape != (4, 4):
        raise ValueError(f"expected a 4x4 transform, got shape {matrix.shape}")
    return pose_from_arrays(matrix[:3, 3], matrix_to_quat(matrix[:3, :3]))


def compose(a: Pose, b: Pose) -> Pose:
    """``a * b``: pose ``b`` (given in frame ``a``) expressed in ``a``'s parent frame."""
    return matrix_to_pose(pose_to_matrix(a) @ pose_to_matrix(b))


def inverse(pose: Pose) -> Pose:
    """The inverse transform: the parent's pose in the child frame."""
    matrix = pose_to_matrix(pose)
    inv = np.eye(4)
    inv[:3, :3] = matrix[:3, :3].T
    inv[:3, 3] = -matrix[:3, :3].T @ matrix[:3, 3]
    return matrix_to_pose(inv)


def slerp(a: ArrayLike, b: ArrayLike, s: float) -> np.ndarray:
    """Spherical interpolation from unit quaternion ``a`` (s=0) to ``b`` (s=1), the short way round."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    dot = float(a @ b)
    if dot < 0:
        b, dot = -b, -dot
    if dot > 0.9995:
        return quat_normalise(a + s * (b - a))
    theta = np.arccos(dot)
    return quat_normalise((np.sin((1 - s) * theta) * a + np.sin(s * theta) * b) / np.sin(theta))
