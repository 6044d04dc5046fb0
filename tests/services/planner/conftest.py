"""Fixtures for the planner's tests: the robot's kinematics, the task layer, noise-free scene starts."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from common.messages import Header, ObservedState, SetNoise, WorldDescription
from common.robot import Kinematics, load_robot
from services.planner.symbolic import SymbolicPlanner, TaskPlanner
from services.twin.sim import Sim

H = Header(robot="sim", seq=0, stamp_ns=0)


def observe(sim: Sim) -> tuple[ObservedState, WorldDescription]:
    """What the planner gets from the twin now: the observed state and the world description."""
    return sim.observe(H), sim.world(H)


@pytest.fixture(scope="session")
def kinematics() -> Kinematics:
    """The shared Pinocchio kinematics of the OpenArm (building it loads meshes: once per session)."""
    return Kinematics(load_robot("openarm"))


@pytest.fixture(scope="session")
def symbolic() -> SymbolicPlanner:
    """The task planner on the shipped domain."""
    return SymbolicPlanner()


@pytest.fixture(scope="session")
def task_planner(kinematics, symbolic) -> TaskPlanner:
    """The whole symbolic layer: derived geometric facts, then Fast Downward."""
    return TaskPlanner(kinematics, symbolic)


@pytest.fixture(scope="session")
def _planner_sims() -> dict[str, Sim]:
    return {}


@pytest.fixture
def scene_start(_planner_sims) -> Callable[[str], Sim]:
    """``scene_start("coaster")``: the real scene, seed 0, at its start, with noise off (``SetNoise()``)."""

    def start(scene: str) -> Sim:
        if scene not in _planner_sims:
            _planner_sims[scene] = Sim(scene, 0)
        sim = _planner_sims[scene]
        sim.reset(seed=0)
        sim.inject(SetNoise())
        return sim

    return start
