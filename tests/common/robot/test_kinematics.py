"""Pinocchio kinematics against MuJoCo's, and inverse kinematics on the shared model."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from common.errors import ConfigError
from common.messages import Pose
from common.robot import RobotDescription, compile_spec
from common.robot.kinematics import Kinematics
from common.robot.transforms import (
    matrix_to_quat,
    pose_from_arrays,
    pose_to_arrays,
    pose_to_matrix,
    quat_angle,
)

FK_SAMPLES = 100
IK_SAMPLES = 60
FK_TOLERANCE_M = 1e-9
FK_TOLERANCE_RAD = 1e-9


@pytest.fixture(scope="module")
def scene(robot: RobotDescription, base: Pose) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The robot attached at ``base`` beside a free-floating box, so robot qpos does not start at 0."""
    spec = mujoco.MjSpec()
    box = spec.worldbody.add_body(name="box", pos=[1.0, 0.0, 0.0])
    box.add_freejoint()
    box.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.02, 0.02, 0.02])
    robot.attach_to(spec, base)
    model = compile_spec(spec)
    return model, mujoco.MjData(model)


def _random_q(model: mujoco.MjModel, rng: np.random.Generator) -> dict[str, float]:
    """Every hinge of the model at a uniformly random value within its range."""
    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    return {model.joint(j).name: float(rng.uniform(*model.jnt_range[j])) for j in hinges}


def _errors(pose: Pose, position: np.ndarray, quaternion: np.ndarray) -> tuple[float, float]:
    got_position, got_quaternion = pose_to_arrays(pose)
    return float(np.abs(got_position - position).max()), quat_angle(got_quaternion, quaternion)


def test_joint_names_and_order_match_mujoco(kinematics: Kinematics, scene: tuple) -> None:
    model, _ = scene
    hinges = sorted(
        (model.jnt_qposadr[j], model.joint(j).name)
        for j in range(model.njnt)
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
    )
    assert kinematics.joint_names == tuple(name for _, name in hinges)
    assert kinematics.model.nq == len(hinges)


def test_joint_limits_match_mujoco(robot: RobotDescription, kinematics: Kinematics, scene: tuple) -> None:
    model, _ = scene
    for side, arm in robot.arms.items():
        expected = [tuple(model.joint(j).range) for j in arm.joints]
        np.testing.assert_allclose(kinematics.joint_limits(side), expected, atol=0.0)


def test_fk_matches_mujoco_for_every_arm_body_and_ee_site(
    robot: RobotDescription, kinematics: Kinematics, scene: tuple
) -> None:
    model, data = scene
    rng = np.random.default_rng(3)
    worst_m, worst_rad = 0.0, 0.0
    for _ in range(FK_SAMPLES):
        q = _random_q(model, rng)
        for name, value in q.items():
            data.qpos[model.joint(name).qposadr[0]] = value
        mujoco.mj_kinematics(model, data)
        for side, arm in robot.arms.items():
            for body in arm.bodies:
                index = model.body(body).id
                errors = _errors(kinematics.body_pose(body, q), data.xpos[index], data.xquat[index])
                worst_m, worst_rad = max(worst_m, errors[0]), max(worst_rad, errors[1])
            site = model.site(arm.ee_site).id
            site_quat = matrix_to_quat(data.site_xmat[site].reshape(3, 3))
            errors = _errors(kinematics.fk(side, [q[j] for j in arm.joints]), data.site_xpos[site], site_quat)
            worst_m, worst_rad = max(worst_m, errors[0]), max(worst_rad, errors[1])
    assert worst_m < FK_TOLERANCE_M
    assert worst_rad < FK_TOLERANCE_RAD


def test_fk_of_missing_joints_uses_home(robot: RobotDescription, kinematics: Kinematics) -> None:
    arm = robot.arms["left"]
    home = [robot.home_q[j] for j in arm.joints]
    body = robot.grasp_sites[arm.ee_site][0]
    full = pose_to_arrays(kinematics.body_pose(body, {}))
    explicit = pose_to_arrays(kinematics.body_pose(body, dict(zip(arm.joints, home, strict=True))))
    np.testing.assert_array_equal(full[0], explicit[0])


def _reachable_targets(kinematics: Kinematics, count: int) -> list[tuple[str, Pose]]:
    """World poses the arms reach, from FK of random joint values within limits."""
    rng = np.random.default_rng(11)
    targets = []
    for index in range(count):
        side = ("left", "right")[index % 2]
        limits = np.array(kinematics.joint_limits(side))
        targets.append((side, kinematics.fk(side, rng.uniform(limits[:, 0], limits[:, 1]))))
    return targets


def test_ik_reaches_random_reachable_targets_within_limits(kinematics: Kinematics) -> None:
    successes = 0
    for side, target in _reachable_targets(kinematics, IK_SAMPLES):
        result = kinematics.solve_ik(side, target)
        limits = np.array(kinematics.joint_limits(side))
        assert np.all(limits[:, 0] <= result.q) and np.all(np.array(result.q) <= limits[:, 1])
        within = result.position_error_m <= 5e-4 and result.orientation_error_rad <= 5e-3
        assert result.success == within
        if not result.success:
            continue
        successes += 1
        position_error, rotation_error = _errors(kinematics.fk(side, result.q), *pose_to_arrays(target))
        assert position_error <= 5e-4 and result.position_error_m <= 5e-4
        assert rotation_error <= 5e-3 and result.orientation_error_rad <= 5e-3
    assert successes / IK_SAMPLES >= 0.9


def test_ik_flags_an_unreachable_target_with_its_error(kinematics: Kinematics, base: Pose) -> None:
    position, quaternion = pose_to_arrays(base)
    far = pose_from_arrays(position + np.array([2.0, 0.0, 0.0]), quaternion)
    result = kinematics.solve_ik("left", far, restarts=2)
    assert not result.success
    assert result.position_error_m > 1.0
    assert len(result.q) == 7


def test_position_only_ik_ignores_orientation(kinematics: Kinematics) -> None:
    rng = np.random.default_rng(5)
    for side, target in _reachable_targets(kinematics, 10):
        position, _ = pose_to_arrays(target)
        anyhow = pose_from_arrays(position, rng.normal(size=4))
        result = kinematics.solve_ik(side, anyhow, orientation=False)
        assert result.success and result.position_error_m <= 5e-4


def test_ik_from_the_solution_as_seed_needs_no_iterations(kinematics: Kinematics) -> None:
    side, target = _reachable_targets(kinematics, 2)[1]
    first = kinematics.solve_ik(side, target)
    again = kinematics.solve_ik(side, kinematics.fk(side, first.q), seed=first.q)
    assert again.success and again.iterations == 0
    assert again.q == first.q


def test_ik_takes_the_4x4_world_transform_fk_matrix_gives(kinematics: Kinematics) -> None:
    rng = np.random.default_rng(11)
    for side in ("left", "right"):
        limits = np.array(kinematics.joint_limits(side))
        q = rng.uniform(limits[:, 0], limits[:, 1])
        matrix = kinematics.fk_matrix(side, q)
        np.testing.assert_allclose(matrix, pose_to_matrix(kinematics.fk(side, q)), atol=1e-12)
        moved = matrix.copy()
        moved[:3, 3] += [0.01, -0.01, 0.005]
        result = kinematics.solve_ik(side, moved, q)
        reached = kinematics.fk(side, result.q)
        position_error, rotation_error = _errors(reached, moved[:3, 3], matrix_to_quat(moved[:3, :3]))
        assert result.success and position_error <= 5e-4 and rotation_error <= 5e-3


def test_raises_if_a_transform_target_is_not_a_finite_4x4(kinematics: Kinematics) -> None:
    with pytest.raises(ConfigError, match="a Pose or a finite 4x4 transform"):
        kinematics.solve_ik("left", np.eye(3))
    broken = np.eye(4)
    broken[0, 3] = np.inf
    with pytest.raises(ConfigError, match="a Pose or a finite 4x4 transform"):
        kinematics.solve_ik("left", broken)


def test_raises_if_arm_is_unknown(kinematics: Kinematics) -> None:
    with pytest.raises(ConfigError, match="no arm 'middle'"):
        kinematics.fk("middle", [0.0] * 7)


def test_raises_if_q_has_the_wrong_length_or_is_not_finite(kinematics: Kinematics) -> None:
    with pytest.raises(ConfigError, match="needs 7 finite joint values"):
        kinematics.fk("left", [0.0] * 6)
    with pytest.raises(ConfigError, match="needs 7 finite joint values"):
        kinematics.solve_ik("left", Pose(), seed=[float("nan")] * 7)


def test_raises_if_body_or_joint_is_unknown(kinematics: Kinematics) -> None:
    with pytest.raises(ConfigError, match="no body 'elbow'"):
        kinematics.body_pose("elbow", {})
    with pytest.raises(ConfigError, match="unknown joints \\['knee'\\]"):
        kinematics.body_pose("openarm_left_link1", {"knee": 0.0})


def test_geometry_holds_every_collision_geom(kinematics: Kinematics, scene: tuple) -> None:
    model, _ = scene
    robot_collision = {
        model.geom(g).name for g in range(model.ngeom) if model.geom_contype[g] and model.geom(g).name != ""
    }
    assert {g.name for g in kinematics.geometry.geometryObjects} >= robot_collision - {""}
