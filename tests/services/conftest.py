"""Fixtures the services' tests share: built once per session for the planner's and the executor's
tests alike (the kinematics load meshes; the hybrid planner builds its collision geometry)."""

from __future__ import annotations

import pytest

from common.robot import Kinematics, load_robot
from services.planner.hybrid import HybridPlanner


@pytest.fixture(scope="session")
def kinematics() -> Kinematics:
    """The shared Pinocchio kinematics of the OpenArm."""
    return Kinematics(load_robot("openarm"))


@pytest.fixture(scope="session")
def hybrid() -> HybridPlanner:
    """The hybrid planner (its own kinematics and domain), seed 1."""
    return HybridPlanner()
