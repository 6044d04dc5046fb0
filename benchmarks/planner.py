"""Planner benchmarks: full plan per scene (symbolic and geometric parts), IK, collision checks, OMPL,
and the reaction policies against the full plan.

Every scene starts as the planner's tests start it: the real twin scene,
seed 0, noise off, observed once. The full plan is timed ``reps`` times per
scene (median); its symbolic part (derived facts and Fast Downward, and Fast
Downward alone) is timed on the same inputs in the same rounds, and the
geometric part is the full time less the symbolic one. IK is timed on targets
known to be reachable (FK of random joint values within limits). Collision
checks are counted at random configurations of both arms in each scene and at
home. A transit (:meth:`ArmMotion.plan`) to random collision-free goals is
timed whole and inside OMPL (the search and simplification), the rest being
the planner's own start/goal checks and dense re-check; every grounding the
planner makes times OMPL the same way, so the full plan and each policy report
the OMPL time inside them too. The policies answer a request at the plan's
first step after the scene's grasped object moved (the same request for all
three), each timed ``reps`` times, beside its target and the scene's full plan.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from benchmarks.bus import _beside, _percentile
from common.messages import (
    Fact,
    Header,
    MoveObject,
    ObservedState,
    Plan,
    Pose,
    ReactionRequest,
    SetNoise,
    Trigger,
    Vec3,
    WorldDescription,
)
from services.planner.errors import NotApplicableError, PlannerError
from services.planner.hybrid import HybridPlanner
from services.planner.motion import ArmMotion
from services.planner.policies import POLICY_NAMES, Policies
from services.planner.scene_model import SceneModel
from services.planner.templates import Grounding
from services.twin.scenes import SCENES
from services.twin.sim import Sim

__all__ = ["GOALS", "run", "table_rows"]

H = Header(robot="sim", seq=0, stamp_ns=0)
GOALS = {
    "pour": [Fact("poured", ("container", "target"))],
    "coaster": [Fact("on", ("bottle", "coaster"))],
    "coaster_handover": [Fact("on", ("bottle", "coaster"))],
    "plug": [Fact("disconnected", ("plug",))],
}
"""Each scene's task as a goal (the paper's tasks; the planner's tests use the same)."""
TARGETS_MS = {"geom.adapt": 10.0, "geom.replan": 300.0, "symb.replan": 2000.0}
"""Median time each policy must stay under (issue 5)."""
TRANSIT_BUDGET_S = 1.0
"""Longest OMPL search of one benchmark transit."""
MOVED = {"pour": "container", "coaster": "bottle", "coaster_handover": "bottle", "plug": "plug"}
"""The object each scene's first action grasps: the one moved before the policies answer."""
MOVE_MM = (20, 10, 0)
MOVE = Vec3(*(v / 1000 for v in MOVE_MM))
PLAN_ID = {"header": H, "plan_id": "bench"}


class _Clock:
    """Seconds spent in OMPL by every motion that shares this clock."""

    def __init__(self) -> None:
        self.ompl_s = 0.0

    def ms_since(self, mark_s: float) -> float:
        return (self.ompl_s - mark_s) * 1e3


class _TimedMotion(ArmMotion):
    """An :class:`ArmMotion` that adds the time it spends in OMPL (search and simplify) to ``clock``."""

    def __init__(self, scene: SceneModel, arm: str, clock: _Clock, *, seed: int) -> None:
        super().__init__(scene, arm, seed=seed)
        self.clock = clock

    def _search(self, *args: Any) -> np.ndarray:
        started = time.perf_counter()
        try:
            return super()._search(*args)
        finally:
            self.clock.ompl_s += time.perf_counter() - started


class _TimedPlanner(HybridPlanner):
    """A :class:`HybridPlanner` whose groundings time OMPL on ``clock``: the policies use them too."""

    def __init__(self) -> None:
        super().__init__()
        self.clock = _Clock()

    def grounding(self, observed: ObservedState, world: WorldDescription, facts: list[Fact]) -> Grounding:
        grounding = super().grounding(observed, world, facts)
        grounding.motions = {
            arm: _TimedMotion(grounding.scene, arm, self.clock, seed=motion.seed)
            for arm, motion in grounding.motions.items()
        }
        return grounding


class _Timed(NamedTuple):
    """One call's wall time and the OMPL time inside it (ms)."""

    ms: float
    ompl_ms: float


def _timed(planner: _TimedPlanner, fn: Callable[..., object], *args: Any, **kwargs: Any) -> _Timed:
    """``fn(*args, **kwargs)`` timed, with the OMPL time ``planner``'s motions spent inside it."""
    mark, started = planner.clock.ompl_s, time.perf_counter()
    fn(*args, **kwargs)
    return _Timed((time.perf_counter() - started) * 1e3, planner.clock.ms_since(mark))


def _start(scene: str) -> Sim:
    """The scene as the planner's tests start it: seed 0, noise off."""
    sim = Sim(scene, 0)
    sim.inject(SetNoise())
    return sim


def _plan_times(
    planner: _TimedPlanner, observed: ObservedState, world: WorldDescription, goal: list[Fact], reps: int
) -> tuple[dict[str, Any], Plan]:
    """Median full plan, its symbolic part, Fast Downward alone and OMPL inside (ms); the plan."""
    facts, _ = planner.task.derived_facts(observed, world)
    types = planner.task.symbolic.object_types(
        world, planner.kinematics.description.arms, planner.task.reachability.table.zones
    )
    full, symbolic, solver, plans = [], [], [], []
    for _ in range(reps):
        full.append(_timed(planner, lambda: plans.append(planner.plan(observed, world, goal, **PLAN_ID))))
        symbolic.append(_timed(planner, planner.task.plan, observed, world, goal).ms)
        solver.append(_timed(planner, planner.task.symbolic.solve, types, [*observed.facts, *facts], goal).ms)
    median, sym = statistics.median(f.ms for f in full), statistics.median(symbolic)
    figures = {
        "median_ms": median,
        "symbolic_ms": sym,
        "fast_downward_ms": statistics.median(solver),
        "geometric_ms": statistics.median(f.ms - s for f, s in zip(full, symbolic, strict=True)),
        "ompl_ms": statistics.median(f.ompl_ms for f in full),
        "symbolic_share": round(sym / median, 3),
    }
    return figures, plans[-1]


def _ik(planner: HybridPlanner, arm: str, samples: int, rng: np.random.Generator) -> dict[str, Any]:
    """IK from home on FK of random joint values: success rate and time (ms), FK time as baseline."""
    kin = planner.kinematics
    lower, upper = np.array(kin.joint_limits(arm)).T
    times, fk_times, hits = [], [], 0
    for _ in range(samples):
        q = rng.uniform(lower, upper)
        started = time.perf_counter()
        target = kin.fk(arm, q)
        fk_times.append((time.perf_counter() - started) * 1e3)
        started = time.perf_counter()
        hits += kin.solve_ik(arm, target).success
        times.append((time.perf_counter() - started) * 1e3)
    return {
        "success_rate": round(hits / samples, 3),
        **_beside("median", "ms", statistics.median(times), statistics.median(fk_times)),
        "p99_ms": _percentile(times, 0.99),
        "baseline": "FK of the same target",
    }


def _random_q(grounding: Grounding, rng: np.random.Generator) -> np.ndarray:
    """The start ``q`` with every arm at random joint values within its limits."""
    q = grounding.q.copy()
    for motion in grounding.motions.values():
        q = motion.full(q, rng.uniform(*motion.limits.T))
    return q


def _checks_per_s(scene: SceneModel, configurations: list[np.ndarray]) -> float:
    before, started = scene.checks, time.perf_counter()
    for q in configurations:
        scene.in_collision(q)
    return (scene.checks - before) / (time.perf_counter() - started)


def _collisions(grounding: Grounding, checks: int, rng: np.random.Generator) -> dict[str, Any]:
    """Collision checks per second at random configurations, beside the same count at home."""
    scene = grounding.scene
    randoms = [_random_q(grounding, rng) for _ in range(checks)]
    colliding = sum(scene.in_collision(q) for q in randoms) / checks
    random_rate = _checks_per_s(scene, randoms)
    home_rate = _checks_per_s(scene, [scene.q_full()] * checks)
    return {
        **_beside("random", "checks_per_s", random_rate, home_rate),
        "random_colliding": round(colliding, 3),
        "baseline": "the same number of checks at home",
    }


def _free_goal(grounding: Grounding, motion: ArmMotion, rng: np.random.Generator) -> np.ndarray:
    while True:
        goal = rng.uniform(*motion.limits.T)
        if not grounding.scene.in_collision(motion.full(grounding.q, goal)):
            return goal


def _transits(
    planner: _TimedPlanner, grounding: Grounding, count: int, rng: np.random.Generator
) -> dict[str, Any]:
    """ArmMotion.plan from the start to random free goals: whole call vs OMPL inside (median ms)."""
    times, failed = [], 0
    for k in range(count):
        motion = grounding.motions[sorted(grounding.motions)[k % len(grounding.motions)]]
        goal = _free_goal(grounding, motion, rng)
        try:
            times.append(_timed(planner, motion.plan, grounding.q, goal, budget_s=TRANSIT_BUDGET_S))
        except PlannerError:
            failed += 1
    if not times:
        return {"failed": failed}
    plan_ms, ompl_ms = statistics.median(t.ms for t in times), statistics.median(t.ompl_ms for t in times)
    return {
        "plan_call_ms": plan_ms,
        "ompl_ms": ompl_ms,
        "overhead_ms": statistics.median(t.ms - t.ompl_ms for t in times),
        "ompl_share": round(ompl_ms / plan_ms, 3),
        "failed": failed,
    }


def _request(policy: str, plan: Plan, moved: str) -> ReactionRequest:
    """A request for ``policy`` at the plan's first step, stating the object's offset."""
    action = plan.actions[0]
    trigger = Trigger("bench", "bench", offsets={moved: Pose(position=MOVE)})
    return ReactionRequest(
        H, f"bench-{policy}", policy, plan.plan_id, plan.revision, action.id, action.steps[0].id, [trigger]
    )


def _scene_policies(
    planner: _TimedPlanner, sim: Sim, plan: Plan, plan_ms: float, reps: int
) -> dict[str, dict[str, Any]]:
    """Each policy's median time (ms) once the scene's grasped object moved, beside the full plan."""
    moved = MOVED[sim.scene_name]
    sim.inject(MoveObject(moved, delta=MOVE))
    observed, world = sim.observe(H), sim.world(H)
    policies, figures = Policies(planner), {}
    for name in POLICY_NAMES:
        request = _request(name, plan, moved)
        try:
            times = [_timed(planner, policies.answer, request, plan, observed, world) for _ in range(reps)]
        except NotApplicableError as error:
            figures[name] = {"not_applicable": str(error)}
            continue
        median = statistics.median(t.ms for t in times)
        figures[name] = {
            "median_ms": median,
            "ompl_ms": statistics.median(t.ompl_ms for t in times),
            "plan_ratio": round(median / plan_ms, 3),
        }
    return figures


def _policies(per_scene: dict[str, dict[str, dict[str, Any]]]) -> dict[str, Any]:
    """Per policy: the median over every scene it answered, beside its target and the full plans."""
    figures: dict[str, Any] = {
        "request": f"{MOVE_MM} mm offset of the grasped object at the first step of the plan",
    }
    for name in POLICY_NAMES:
        scenes = {scene: policies[name] for scene, policies in per_scene.items()}
        answered = [f for f in scenes.values() if "median_ms" in f]
        median = statistics.median(f["median_ms"] for f in answered) if answered else None
        figures[name] = {
            "median_ms": median,
            "target_ms": TARGETS_MS[name],
            "target_ratio": round(median / TARGETS_MS[name], 3) if median is not None else None,
            "plan_ratio": statistics.median(f["plan_ratio"] for f in answered) if answered else None,
            "scenes": scenes,
        }
    return figures


def run(reps: int = 5, ik_samples: int = 200, checks: int = 2000, transits: int = 10) -> dict[str, Any]:
    """Every planner benchmark once: figures per scene, arm and policy, beside a baseline or target."""
    rng = np.random.default_rng(0)
    planner = _TimedPlanner()
    plans, collisions, ompl, policies = {}, {}, {}, {}
    for scene in SCENES:
        sim = _start(scene)
        observed, world = sim.observe(H), sim.world(H)
        plans[scene], plan = _plan_times(planner, observed, world, GOALS[scene], reps)
        facts = planner.task.plan(observed, world, GOALS[scene]).facts
        grounding = planner.grounding(observed, world, facts)
        collisions[scene] = _collisions(grounding, checks, rng)
        ompl[scene] = _transits(planner, grounding, transits, rng)
        policies[scene] = _scene_policies(planner, sim, plan, plans[scene]["median_ms"], reps)
    arms = planner.kinematics.description.arms
    return {
        "machine": {"cpus": os.cpu_count()},
        "plan": plans,
        "ik": {arm: _ik(planner, arm, ik_samples, rng) for arm in arms},
        "collision": collisions,
        "ompl": ompl,
        "policies": _policies(policies),
    }


def table_rows(figures: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """``figures`` with nested groups flattened (``plan.pour``), for a table of one figure a row."""
    rows: dict[str, dict[str, Any]] = {}
    for group, values in figures.items():
        flat = {k: v for k, v in values.items() if not isinstance(v, dict)}
        if flat:
            rows[group] = flat
        for name, value in values.items():
            if isinstance(value, dict):
                rows |= table_rows({f"{group}.{name}": value})
    return rows
