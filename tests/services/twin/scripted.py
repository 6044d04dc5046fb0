"""Scripted robot poses for twin tests: side grasps from the shared IK, set directly as joint positions."""

from __future__ import annotations

import functools

import numpy as np

from common.messages import GripperTarget, Header, Pose, Quat, Vec3
from common.robot import load_robot
from common.robot.kinematics import Kinematics
from services.twin.sim import Sim

H = Header(robot="sim", seq=0, stamp_ns=0)
SIDE_GRASP = Quat(0.70710678, 0.0, -0.70710678, 0.0)
"""Hand axis along +x (towards the object), jaws closing along world y."""


@functools.cache
def kinematics(robot: str = "openarm") -> Kinematics:
    return Kinematics(load_robot(robot))


def facts(sim: Sim) -> set[str]:
    return {str(f) for f in sim.observe(H).facts}


def hand_at(sim: Sim, arm: str, position) -> None:
    """Put ``arm``'s grasp site at ``position`` in a side grasp (IK), hand open, and hold there."""
    result = kinematics(sim.robot.name).solve_ik(arm, Pose(position=Vec3(*position), orientation=SIDE_GRASP))
    assert result.success, result
    sim.set_joint_positions(dict(zip(sim.robot.arms[arm].joints, result.q, strict=True)))


def grasp(sim: Sim, obj: str, arm: str = "right", *, settle_s: float = 0.4) -> None:
    """Close ``arm``'s hand on ``obj`` around its centre and let the grip settle."""
    position, _ = sim.true_pose(obj)
    hand_at(sim, arm, position)
    sim.command_gripper(sim.time_ns, GripperTarget(arm, 0.0))
    steps(sim, settle_s)


def steps(sim: Sim, seconds: float) -> None:
    sim.step(round(seconds * 1e9 / sim.dt_ns))


def arm_q(sim: Sim, arm: str = "right") -> np.ndarray:
    return np.array([sim.data.joint(j).qpos[0] for j in sim.robot.arms[arm].joints])
