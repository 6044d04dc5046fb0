"""The robot description: names, physics settings, attaching into a scene, and the robot holding still."""

from __future__ import annotations

import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

from common.errors import ConfigError
from common.messages import Pose
from common.robot import RobotDescription, compile_spec, load_robot
from common.robot.transforms import matrix_to_quat, pose_to_arrays, quat_angle


def _set_joints(model: mujoco.MjModel, data: mujoco.MjData, q: dict[str, float]) -> None:
    for name, value in q.items():
        data.qpos[model.joint(name).qposadr[0]] = value


def _hold(robot: RobotDescription, model: mujoco.MjModel, data: mujoco.MjData, q: dict[str, float]) -> None:
    """Command every servo to the joint values ``q`` (the gripper follows its first finger joint)."""
    for arm in robot.arms.values():
        for joint, actuator in zip(arm.joints, arm.actuators, strict=True):
            data.ctrl[model.actuator(actuator).id] = q[joint]
        data.ctrl[model.actuator(arm.gripper_actuator).id] = q[arm.finger_joints[0]]


def _arm_q(robot: RobotDescription, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    return np.array([data.qpos[model.joint(j).qposadr[0]] for arm in robot.arms.values() for j in arm.joints])


def _settled_at_home(robot: RobotDescription, model: mujoco.MjModel) -> mujoco.MjData:
    data = mujoco.MjData(model)
    _set_joints(model, data, robot.home_q)
    _hold(robot, model, data, robot.home_q)
    mujoco.mj_forward(model, data)
    return data


def _sag_after_one_second_m(robot: RobotDescription, model: mujoco.MjModel) -> float:
    data = _settled_at_home(robot, model)
    hands = [model.body(robot.grasp_sites[arm.ee_site][0]).id for arm in robot.arms.values()]
    start = data.xpos[hands].copy()
    mujoco.mj_step(model, data, round(1.0 / model.opt.timestep))
    return float(np.linalg.norm(data.xpos[hands] - start, axis=1).max())


def test_load_robot_error_lists_the_known_robots() -> None:
    with pytest.raises(ConfigError, match=r"unknown robot 'nope'; known robots: \['openarm'\]"):
        load_robot("nope")


def test_raises_if_finger_gain_is_not_positive() -> None:
    with pytest.raises(ConfigError, match="finger_kp"):
        load_robot(finger_kp=0.0)


def test_unknown_arm_error_lists_the_arms(robot: RobotDescription) -> None:
    with pytest.raises(ConfigError, match=r"no arm 'middle'; arms: \['left', 'right'\]"):
        robot.arm("middle")


def test_every_named_element_exists_in_the_model(robot: RobotDescription) -> None:
    model = robot.spec().compile()
    for arm in robot.arms.values():
        for joint in (*arm.joints, *arm.finger_joints):
            assert model.joint(joint).type == mujoco.mjtJoint.mjJNT_HINGE
        for actuator in (*arm.actuators, arm.gripper_actuator):
            model.actuator(actuator)
        for body in arm.bodies:
            model.body(body)
        model.site(arm.ee_site)
    assert set(robot.home_q) == {model.joint(j).name for j in range(model.njnt)}


def test_spec_adds_gravity_compensation_servo_gains_and_contact_options(robot: RobotDescription) -> None:
    model = robot.spec().compile()
    assert np.all(model.body_gravcomp[1:] == 1.0)
    assert np.all(model.jnt_actgravcomp == 1)
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.impratio == 10.0
    assert model.opt.timestep == 0.002
    left = robot.arms["left"]
    gains = [(model.actuator(a).gainprm[0], model.actuator(a).forcerange[1]) for a in left.actuators]
    assert gains == [(230, 40), (230, 40), (190, 27), (190, 27), (30, 7), (30, 7), (30, 7)]
    assert model.actuator(left.gripper_actuator).gainprm[0] == 100.0


def test_finger_gain_is_configurable() -> None:
    robot = load_robot(finger_kp=30.0)
    model = robot.spec().compile()
    actuator = model.actuator(robot.arms["right"].gripper_actuator)
    assert actuator.gainprm[0] == 30.0
    assert actuator.biasprm[1] == -30.0


def test_each_spec_is_fresh(robot: RobotDescription) -> None:
    first = robot.spec()
    first.body("openarm_left_link1").gravcomp = 0.0
    model = robot.spec().compile()
    assert model.body_gravcomp[model.body("openarm_left_link1").id] == 1.0


def test_home_is_within_limits_and_touches_nothing(robot: RobotDescription) -> None:
    model = robot.spec().compile()
    data = _settled_at_home(robot, model)
    for name, value in robot.home_q.items():
        low, high = model.joint(name).range
        assert low <= value <= high, name
    assert data.ncon == 0


def test_attach_keeps_names_sets_options_and_places_the_root(
    robot: RobotDescription, base: Pose, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    scene = mujoco.MjSpec()
    scene.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1])
    robot.attach_to(scene, base)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = compile_spec(scene)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    origin = model.site("arm_origin").id
    position, quaternion = pose_to_arrays(base)
    np.testing.assert_allclose(data.site_xpos[origin], position, atol=1e-12)
    assert quat_angle(matrix_to_quat(data.site_xmat[origin].reshape(3, 3)), quaternion) < 1e-12
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and model.opt.impratio == 10.0
    assert model.opt.timestep == 0.002
    assert model.actuator(robot.arms["left"].actuators[0]).name == "left_joint1_ctrl"
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_hand_sags_less_than_2mm_in_one_second_at_home(robot: RobotDescription) -> None:
    assert _sag_after_one_second_m(robot, robot.spec().compile()) < 2e-3


def test_vendor_model_without_gravity_compensation_sags(robot: RobotDescription) -> None:
    """Why the description adds gravcomp: the vendor model alone lets the hand drop."""
    vendor = mujoco.MjModel.from_xml_path(str(robot.mjcf_path))
    assert _sag_after_one_second_m(robot, vendor) > 2e-3


def test_servos_track_a_joint_space_move(robot: RobotDescription) -> None:
    model = robot.spec().compile()
    data = _settled_at_home(robot, model)
    offsets = {
        "left": (-0.3, -0.2, 0.3, -0.5, 0.4, 0.2, 0.5),
        "right": (0.3, 0.2, -0.3, -0.5, -0.4, -0.2, -0.5),
    }
    target = dict(robot.home_q)
    for side, arm in robot.arms.items():
        for joint, offset in zip(arm.joints, offsets[side], strict=True):
            target[joint] += offset
    ramp_steps = 500
    for step in range(1, 2 * ramp_steps + 1):
        share = min(1.0, step / ramp_steps)
        _hold(
            robot, model, data, {j: robot.home_q[j] + share * (target[j] - robot.home_q[j]) for j in target}
        )
        mujoco.mj_step(model, data)
    wanted = np.array([target[j] for arm in robot.arms.values() for j in arm.joints])
    assert np.abs(_arm_q(robot, model, data) - wanted).max() < 0.01


@pytest.mark.parametrize("side", ["left", "right"])
def test_finger_servo_closes_and_opens(robot: RobotDescription, side: str) -> None:
    model = robot.spec().compile()
    data = _settled_at_home(robot, model)
    arm = robot.arms[side]
    fingers = [model.joint(j).qposadr[0] for j in arm.finger_joints]
    for goal in (arm.gripper_closed, arm.gripper_open):
        data.ctrl[model.actuator(arm.gripper_actuator).id] = goal
        mujoco.mj_step(model, data, 500)
        np.testing.assert_allclose(data.qpos[fingers], goal, atol=0.01)
