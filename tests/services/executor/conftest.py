"""Fixtures for the executor's tests: each scene's Sim at its start (noise off), the hybrid planner's plan
for it (made once per session), and closed loops of Sim + Runner (+ reactivity Engine + planner)."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from cli.loop import Loop
from common.messages import Plan, SetNoise, SetReleaseForce
from services.executor.runner import Runner, RunnerConfig
from services.reactivity.engine import Engine, EngineConfig
from services.reactivity.library import BUILTIN_DIR, Library, load_library
from services.twin.sim import Sim
from tests.services.planner.conftest import GOALS, H

SCENES = list(GOALS)


@pytest.fixture(scope="session")
def library() -> Library:
    library = load_library([BUILTIN_DIR])
    assert not library.errors, library.errors
    return library


@pytest.fixture(scope="session")
def _sims() -> dict[str, Sim]:
    return {}


@pytest.fixture(scope="session")
def _plans() -> dict[str, Plan]:
    return {}


@pytest.fixture
def scene_start(_sims) -> Callable[..., Sim]:
    """``scene_start("plug", release_force_n=60)``: the scene, seed 0, at its start, noise off."""

    def start(scene: str, *, release_force_n: float | None = None) -> Sim:
        if scene not in _sims:
            _sims[scene] = Sim(scene, 0)
            _sims[scene].inject(SetNoise())
        sim = _sims[scene]
        sim.reset(seed=0)
        if release_force_n is not None:
            sim.inject(SetReleaseForce("plug", release_force_n))
        return sim

    return start


@pytest.fixture
def plan_for(scene_start, hybrid, _plans) -> Callable[[str], Plan]:
    """``plan_for("coaster")``: the hybrid planner's plan from the scene's start (once per session)."""

    def plan(scene: str) -> Plan:
        if scene not in _plans:
            sim = scene_start(scene)
            _plans[scene] = hybrid.plan(
                sim.observe(H), sim.world(H), GOALS[scene], header=H, plan_id=f"plan-{scene}"
            )
        return _plans[scene]

    return plan


@pytest.fixture
def make_loop(scene_start, kinematics, hybrid, library) -> Callable[..., Loop]:
    """``make_loop("coaster", mode="reactive", engine=True)``: the scene at its start, a fresh Runner
    (``config`` fields as keywords), the Engine on the shipped RT library when ``engine``, the planner
    answering reactions and plan requests (after ``planner_delay_s``)."""

    def make(
        scene: str,
        *,
        engine: bool = False,
        planner_delay_s: float = 0.1,
        release_force_n: float | None = None,
        **config,
    ) -> Loop:
        sim = scene_start(scene, release_force_n=release_force_n)
        runner = Runner(RunnerConfig(**config), kinematics)
        reactivity = Engine(library, EngineConfig()) if engine else None
        return Loop(sim, runner, engine=reactivity, planner=hybrid, planner_delay_s=planner_delay_s)

    return make
