"""Fixtures for the planner's tests: the task layer, noise-free scene starts, and the hybrid planner's
plan for each scene's start (the kinematics and the hybrid planner are shared: tests/services/conftest.py)."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import pytest

from common.messages import Fact, Header, ObservedState, Plan, SetNoise, WorldDescription
from services.planner.symbolic import SymbolicPlanner, TaskPlanner
from services.twin.scenes import SCENES, scene_goal
from services.twin.sim import Sim

H = Header(robot="sim", seq=0, stamp_ns=0)
GOALS: dict[str, list[Fact]] = {name: list(scene_goal(name)) for name in SCENES}
"""Each scene's task as a goal (the paper's tasks), as the scene states it."""


class Planned(NamedTuple):
    """A scene's start as the planner saw it, and the plan it made from there."""

    observed: ObservedState
    world: WorldDescription
    plan: Plan


def observe(sim: Sim) -> tuple[ObservedState, WorldDescription]:
    """What the planner gets from the twin now: the observed state and the world description."""
    return sim.observe(H), sim.world(H)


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


@pytest.fixture(scope="session")
def _hybrid_plans() -> dict[str, Planned]:
    return {}


@pytest.fixture
def planned(scene_start, hybrid, _hybrid_plans) -> Callable[[str], Planned]:
    """``planned("coaster")``: the plan for the scene's goal from its start (made once per session)."""

    def plan(scene: str) -> Planned:
        if scene not in _hybrid_plans:
            observed, world = observe(scene_start(scene))
            made = hybrid.plan(observed, world, GOALS[scene], header=H, plan_id=f"plan-{scene}")
            _hybrid_plans[scene] = Planned(observed, world, made)
        return _hybrid_plans[scene]

    return plan
