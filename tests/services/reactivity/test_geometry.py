"""Batched pose arithmetic: both paths of compose agree, and angles are sign-invariant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.messages import Pose, Quat, Vec3
from services.reactivity.geometry import SMALL, angle_between, columns, compose, distances, offset


def _random_poses(n: int, rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.concatenate((rng.normal(size=(n, 3)), q), axis=1)


def test_compose_gives_the_same_on_python_floats_and_on_numpy_columns():
    rng = np.random.default_rng(3)
    parent, child = _random_poses(3 * SMALL, rng), _random_poses(3 * SMALL, rng)
    batched = compose(parent, child)
    small = np.concatenate([compose(parent[i : i + 1], child[i : i + 1]) for i in range(len(parent))])
    assert np.allclose(batched, small)


def test_compose_rotates_the_child_offset_by_the_parent():
    yaw = [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)]
    parent = np.array([[1.0, 0.0, 0.0, *yaw]])
    child = np.array([[0.1, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]])
    assert compose(parent, child)[0] == pytest.approx([1.0, 0.1, 0.0, *yaw])


def test_distances_and_angles_ignore_the_quaternion_sign():
    rng = np.random.default_rng(4)
    a = _random_poses(5, rng)
    b = a.copy()
    b[:, 3:] *= -1
    b[:, 0] += 0.02
    position, cosine = distances(a, b)
    assert position == pytest.approx([0.02] * 5) and cosine == pytest.approx([1.0] * 5)
    assert angle_between(columns(a), columns(b)) == pytest.approx([0.0] * 5, abs=1e-6)


def test_offset_is_observed_minus_expected():
    seen = Pose(position=Vec3(1.0, 2.0, 3.0), orientation=Quat(math.cos(0.1), 0.0, 0.0, math.sin(0.1)))
    moved = offset(seen, Pose(position=Vec3(0.5, 2.0, 3.0)))
    assert (moved.position.x, moved.orientation.w, moved.orientation.z) == pytest.approx(
        (0.5, math.cos(0.1), math.sin(0.1))
    )
