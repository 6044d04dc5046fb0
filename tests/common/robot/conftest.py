"""Shared, expensive-to-build robot fixtures (the Pinocchio build reads every mesh: about 0.6 s)."""

from __future__ import annotations

import pytest

from common.messages import Pose
from common.robot import RobotDescription, load_robot
from common.robot.kinematics import Kinematics
from common.robot.transforms import pose_from_arrays, quat_from_axis_angle

# Off-identity in every component, so a dropped or misapplied base transform cannot hide.
BASE = pose_from_arrays([0.31, -0.22, 0.85], quat_from_axis_angle([0.2, 0.3, 1.0], 0.7))


@pytest.fixture(scope="session")
def robot() -> RobotDescription:
    return load_robot()


@pytest.fixture(scope="session")
def base() -> Pose:
    return BASE


@pytest.fixture(scope="session")
def kinematics(robot: RobotDescription) -> Kinematics:
    return Kinematics(robot, BASE)
