"""Scripted robot motions for twin tests: Cartesian waypoints through the shared IK, run by the Sim.

Two levels. :func:`hand_at` and :func:`grasp` *set* an arm into a side grasp
(joint positions written directly: a quick start pose for tests about facts or
injections). :class:`Script` *moves* an arm the way a controller would: each
waypoint is a grasp-site pose, solved by the shared :class:`Kinematics` seeded
from where the arm was last sent, sent as a sim-stamped ``JointTrajectory``
segment (a straight line in Cartesian space, sampled every few centimetres
and degrees), then the physics runs until the segment ends. No test reaches
into MuJoCo to move the robot; what happens to the objects is physics.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from common.messages import GripperTarget, Header, JointTrajectory, Pose, Quat, TrajectoryPoint, Vec3
from common.robot import load_robot
from common.robot.kinematics import Kinematics
from common.robot.transforms import (
    pose_to_arrays,
    quat_angle,
    quat_from_axis_angle,
    quat_mul,
    quat_normalise,
    slerp,
)
from services.twin.sim import Sim

H = Header(robot="sim", seq=0, stamp_ns=0)
SIDE_GRASP = Quat(0.70710678, 0.0, -0.70710678, 0.0)
"""Hand axis along +x (towards the object), jaws closing along world y."""
_SIDE = np.array([SIDE_GRASP.w, SIDE_GRASP.x, SIDE_GRASP.y, SIDE_GRASP.z])
_SAMPLE_M, _SAMPLE_RAD = 0.02, np.deg2rad(10.0)
"""A straight Cartesian move is solved at least this often (a joint-space line between far poses bows)."""
_MAX_JOINT_STEP_RAD = 0.5
"""Between two samples no joint may turn more: more means IK jumped to another arm configuration."""


@functools.cache
def kinematics(robot: str = "openarm") -> Kinematics:
    return Kinematics(load_robot(robot))


def facts(sim: Sim) -> set[str]:
    return {str(f) for f in sim.observe(H).facts}


def side_grasp(yaw_deg: float = 0.0, roll_deg: float = 0.0) -> Quat:
    """A side grasp with the hand axis yawed ``yaw_deg`` about world z, then rolled about that axis.

    Rolling about the hand's own axis tips whatever the jaws hold, about the
    point between them: how a cup is poured.
    """
    yaw, roll = np.deg2rad(yaw_deg), np.deg2rad(roll_deg)
    yawed = quat_mul(quat_from_axis_angle([0.0, 0.0, 1.0], yaw), _SIDE)
    rolled = quat_mul(quat_from_axis_angle([np.cos(yaw), np.sin(yaw), 0.0], roll), yawed)
    return Quat(*quat_normalise(rolled))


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


class Script:
    """Moves one arm of ``sim`` through grasp-site poses and works its gripper, stepping the physics.

    The arm starts from where it is; every move starts at the sim's present
    time from the joints last sent, so moves chain without jumps.
    """

    def __init__(self, sim: Sim, arm: str = "right") -> None:
        self.sim, self.arm = sim, arm
        self.kin = kinematics(sim.robot.name)
        self.joints = sim.robot.arms[arm].joints
        self.q = arm_q(sim, arm)
        self.pose = self.kin.fk(arm, self.q)

    @property
    def position(self) -> np.ndarray:
        """Where the grasp site was last sent (m, world)."""
        p = self.pose.position
        return np.array([p.x, p.y, p.z])

    def send_to(
        self, position: Sequence[float], orientation: Quat = SIDE_GRASP, duration_s: float = 1.0
    ) -> int:
        """Command a straight move of the grasp site to ``position`` / ``orientation`` over ``duration_s``.

        Only sends the segment (from now); returns the sim time (ns) at which it
        ends, for a caller that steps the physics itself to watch what happens.
        """
        goal = Pose(position=Vec3(*(float(v) for v in position)), orientation=orientation)
        path = self._solve_line(self.pose, goal)
        times = np.linspace(0.0, duration_s * 1e9, len(path) + 1)[1:]
        points = [TrajectoryPoint(0, self.q.tolist())]
        points += [TrajectoryPoint(int(t), q.tolist()) for t, q in zip(times, path, strict=True)]
        start = self.sim.time_ns
        self.sim.command_trajectory(start, JointTrajectory(list(self.joints), points))
        self.q, self.pose = path[-1], goal
        return start + int(times[-1])

    def move_to(
        self,
        position: Sequence[float],
        orientation: Quat = SIDE_GRASP,
        duration_s: float = 1.0,
        *,
        settle_s: float = 0.2,
    ) -> None:
        """Move the grasp site straight to ``position`` / ``orientation``, then wait ``settle_s``."""
        self.send_to(position, orientation, duration_s)
        steps(self.sim, duration_s + settle_s)

    def move_by(self, delta: Sequence[float], duration_s: float = 1.0, *, settle_s: float = 0.2) -> None:
        """Translate the grasp site by ``delta`` (m, world), keeping the hand's orientation."""
        self.move_to(self.position + np.asarray(delta), self.pose.orientation, duration_s, settle_s=settle_s)

    def grip(self, opening: float, settle_s: float = 0.4) -> None:
        """Send the gripper to ``opening`` (0 closed, 1 open) and let the fingers get there."""
        self.sim.command_gripper(self.sim.time_ns, GripperTarget(self.arm, opening))
        steps(self.sim, settle_s)

    def _solve_line(self, start: Pose, goal: Pose) -> list[np.ndarray]:
        """Joint values at samples along the line from ``start`` to ``goal`` (the last is ``goal``)."""
        (p0, q0), (p1, q1) = pose_to_arrays(start), pose_to_arrays(goal)
        distance, angle = float(np.linalg.norm(p1 - p0)), quat_angle(q0, q1)
        count = max(1, int(np.ceil(max(distance / _SAMPLE_M, angle / _SAMPLE_RAD))))
        path, seed = [], self.q
        for s in np.linspace(0.0, 1.0, count + 1)[1:]:
            pose = Pose(position=Vec3(*(p0 + s * (p1 - p0))), orientation=Quat(*slerp(q0, q1, s)))
            result = self.kin.solve_ik(self.arm, pose, seed)
            assert result.success, f"no IK for {self.arm} grasp site at {pose}: {result}"
            q = np.array(result.q)
            jump = float(np.abs(q - seed).max())
            assert jump <= _MAX_JOINT_STEP_RAD, f"IK jumped {jump:.2f} rad between samples, at {pose}"
            path.append(q)
            seed = q
        return path
