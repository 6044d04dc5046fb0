"""Pose and quaternion conventions: checked against MuJoCo's own quaternion functions."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from common.messages import Pose, Quat, Vec3
from common.robot.transforms import (
    compose,
    inverse,
    matrix_to_pose,
    matrix_to_quat,
    pose_from_arrays,
    pose_to_arrays,
    pose_to_matrix,
    quat_angle,
    quat_from_axis_angle,
    quat_mul,
    quat_normalise,
    quat_rotate,
    quat_to_matrix,
    rotation_error,
    slerp,
)

RNG = np.random.default_rng(7)
QUATS = [quat_normalise(RNG.normal(size=4)) for _ in range(200)]


def _mujoco_matrix(q: np.ndarray) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, q)
    return out.reshape(3, 3)


@pytest.mark.parametrize("q", QUATS[:50])
def test_quat_to_matrix_matches_mujoco(q: np.ndarray) -> None:
    np.testing.assert_allclose(quat_to_matrix(q), _mujoco_matrix(q), atol=1e-12)


def test_quat_mul_matches_mujoco() -> None:
    for a, b in zip(QUATS[::2], QUATS[1::2], strict=True):
        expected = np.zeros(4)
        mujoco.mju_mulQuat(expected, a, b)
        np.testing.assert_allclose(quat_mul(a, b), expected, atol=1e-12)


def test_matrix_to_quat_round_trips_with_positive_w() -> None:
    for q in QUATS:
        np.testing.assert_allclose(matrix_to_quat(quat_to_matrix(q)), q, atol=1e-12)


@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -2, 3]])
def test_matrix_to_quat_is_stable_at_half_turns(axis: list[float]) -> None:
    q = quat_from_axis_angle(axis, np.pi)
    assert quat_angle(matrix_to_quat(quat_to_matrix(q)), q) < 1e-12


def test_quat_angle_is_exact_for_tiny_rotations() -> None:
    q = QUATS[0]
    assert quat_angle(q, quat_mul(q, quat_from_axis_angle([0, 0, 1], 1e-9))) == pytest.approx(1e-9, rel=1e-6)
    assert quat_angle(q, -q) < 1e-15


def test_rotation_error_is_the_rotation_vector_from_current_to_target() -> None:
    current = quat_to_matrix(QUATS[3])
    delta = quat_from_axis_angle([1, 2, -1], 0.4)
    target = quat_to_matrix(delta) @ current
    np.testing.assert_allclose(
        rotation_error(current, target), 0.4 * np.array([1, 2, -1]) / np.sqrt(6), atol=1e-12
    )


def test_quat_rotate_turns_x_into_y_about_z() -> None:
    np.testing.assert_allclose(
        quat_rotate(quat_from_axis_angle([0, 0, 1], np.pi / 2), [1, 0, 0]), [0, 1, 0], atol=1e-15
    )


def test_pose_matrix_round_trip() -> None:
    pose = pose_from_arrays([0.1, -0.2, 0.3], QUATS[5])
    back = matrix_to_pose(pose_to_matrix(pose))
    np.testing.assert_allclose(
        np.concatenate(pose_to_arrays(back)), np.concatenate(pose_to_arrays(pose)), atol=1e-12
    )


def test_compose_with_inverse_is_identity() -> None:
    pose = pose_from_arrays([0.4, 0.5, -0.6], QUATS[9])
    np.testing.assert_allclose(pose_to_matrix(compose(pose, inverse(pose))), np.eye(4), atol=1e-12)


def test_compose_applies_the_right_pose_in_the_left_frame() -> None:
    turn = Pose(position=Vec3(1.0, 0.0, 0.0), orientation=Quat(*quat_from_axis_angle([0, 0, 1], np.pi / 2)))
    step = Pose(position=Vec3(1.0, 0.0, 0.0))
    position, _ = pose_to_arrays(compose(turn, step))
    np.testing.assert_allclose(position, [1.0, 1.0, 0.0], atol=1e-12)


def test_pose_from_arrays_normalises_the_quaternion() -> None:
    _, q = pose_to_arrays(pose_from_arrays([0, 0, 0], [-2.0, 0, 0, 0]))
    np.testing.assert_allclose(q, [1.0, 0, 0, 0])


def test_raises_if_quaternion_is_zero() -> None:
    with pytest.raises(ValueError, match="no direction"):
        quat_normalise([0, 0, 0, 0])


def test_raises_if_matrix_is_not_4x4() -> None:
    with pytest.raises(ValueError, match="4x4"):
        matrix_to_pose(np.eye(3))


def test_slerp_runs_from_a_to_b_the_short_way_round():
    a = quat_from_axis_angle([0, 0, 1], 0.0)
    b = quat_from_axis_angle([0, 0, 1], np.pi / 2)
    assert np.allclose(slerp(a, b, 0.0), a) and np.allclose(slerp(a, b, 1.0), b)
    assert quat_angle(slerp(a, b, 0.5), quat_from_axis_angle([0, 0, 1], np.pi / 4)) < 1e-9
    assert quat_angle(slerp(a, -b, 0.5), quat_from_axis_angle([0, 0, 1], np.pi / 4)) < 1e-9
