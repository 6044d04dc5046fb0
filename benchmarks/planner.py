"""Planner benchmarks: full plan per scene (symbolic and geometric parts), IK, collision checks, OMPL,
and the reaction policies against the full plan.

Every scene starts as the planner's tests start it: the real twin scene,
seed 0, noise off, observed once, with the goal the scene asks for
(:func:`~services.twin.scenes.scene_goal`). The full plan is timed ``reps``
times per scene (median); its symbolic part (derived facts and Fast Downward,
and Fast Downward alone) is timed on the same inputs in the same rounds, and
the geometric part is the full time less the symbolic one. IK is timed on
targets known to be reachable (FK of random joint values within limits).
Collision checks are counted at random configurations of both arms in each
scene and at home. A transit (:meth:`ArmMotion.plan`) to random
collision-free goals is timed whole and inside OMPL (the search and
simplification, :attr:`ArmMotion.search_s`), the rest being the planner's own
start/goal checks and dense re-check; the OMPL time of every motion of the
groundings the planner makes during a call is added up the same way, so the
full plan and each policy report the OMPL time inside them too.

The policies answer where the in-hand monitor would ask them: the plan's first
action (which grasps an object) runs in the twin, the object then slips
:data:`IN_HAND_MM` in the hand (``ObjectInHandOffset``, hand frame), and each
policy is asked at the first step of the second action with the trigger the
``in_hand`` monitor fills (observed and expected world poses of the object,
expected = observed hand · planned in-hand transform, their offset, and the
object and hand bound), each timed ``reps`` times, beside its target and the
scene's full plan.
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
    PLANNER_POLICIES,
    Fact,
    Header,
    ObjectInHandOffset,
    ObservedState,
    Plan,
    Pose,
    ReactionRequest,
    SetNoise,
    Trigger,
    Vec3,
    WorldDescription,
)
from common.robot.transforms import compose
from services.planner.errors import NotApplicableError, PlannerError
from services.planner.hybrid import HybridPlanner
from services.planner.motion import ArmMotion
from services.planner.policies import Policies
from services.planner.scene_model import SceneModel
from services.planner.templates import Grounding
from services.reactivity.geometry import offset
from services.twin.scenes import SCENES
from services.twin.sim import Sim

__all__ = ["run", "table_rows"]

H = Header(robot="sim", seq=0, stamp_ns=0)
TARGETS_MS = {"geom.adapt": 10.0, "geom.replan": 300.0, "symb.replan": 2000.0}
"""Median time each policy must stay under (issue 5)."""
TRANSIT_BUDGET_S = 1.0
"""Longest OMPL search of one benchmark transit."""
IN_HAND_MM = (0, 0, 20)
"""How far the grasped object slips in the hand (hand frame) before the policies answer."""
SETTLE_S = 0.1
"""Physics run after each step of the first action, as the planner's tests run it."""
SLIP_STEPS = 100
"""Physics steps after the slip, so the observed state shows the object where it slipped to."""
PLAN_ID = {"header": H, "plan_id": "bench"}


class _Recorded(HybridPlanner):
    """A :class:`HybridPlanner` that keeps the groundings it made since :meth:`forget`.

    The policies ground through the same planner, so the OMPL time of a whole
    call (plan or policy) is the ``search_s`` of those groundings' motions.
    """

    def __init__(self) -> None:
        super().__init__()
        self.made: list[Grounding] = []

    def grounding(self, observed: ObservedState, world: WorldDescription, facts: list[Fact]) -> Grounding:
        made = super().grounding(observed, world, facts)
        self.made.append(made)
        return made

    def forget(self) -> None:
        self.made.clear()

    def ompl_s(self) -> float:
        """Seconds in OMPL of every motion of the groundings made since :meth:`forget`."""
        return sum(motion.search_s for grounding in self.made for motion in grounding.motions.values())


class _Timed(NamedTuple):
    """One call's wall time and the OMPL time inside it (ms)."""

    ms: float
    ompl_ms: float


def _timed(planner: _Recorded, fn: Callable[..., object], *args: Any, **kwargs: Any) -> _Timed:
    """``fn(*args, **kwargs)`` timed, with the OMPL time of the groundings ``planner`` made inside it."""
    planner.forget()
    started = time.perf_counter()
    fn(*args, **kwargs)
    ms = (time.perf_counter() - started) * 1e3
    return _Timed(ms, planner.ompl_s() * 1e3)


def _start(scene: str) -> Sim:
    """The scene as the planner's tests start it: seed 0, noise off."""
    sim = Sim(scene, 0)
    sim.inject(SetNoise())
    return sim


def _plan_times(
    planner: _Recorded, observed: ObservedState, world: WorldDescription, goal: list[Fact], reps: int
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


def _transit(motion: ArmMotion, q: np.ndarray, goal: np.ndarray) -> _Timed:
    """One :meth:`ArmMotion.plan` timed whole and inside OMPL (its ``search_s`` during the call)."""
    mark, started = motion.search_s, time.perf_counter()
    motion.plan(q, goal, budget_s=TRANSIT_BUDGET_S)
    return _Timed((time.perf_counter() - started) * 1e3, (motion.search_s - mark) * 1e3)


def _transits(grounding: Grounding, count: int, rng: np.random.Generator) -> dict[str, Any]:
    """ArmMotion.plan from the start to random free goals: whole call vs OMPL inside (median ms)."""
    times, failed = [], 0
    for k in range(count):
        motion = grounding.motions[sorted(grounding.motions)[k % len(grounding.motions)]]
        goal = _free_goal(grounding, motion, rng)
        try:
            times.append(_transit(motion, grounding.q, goal))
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


def _run_first_action(sim: Sim, plan: Plan) -> None:
    """Send the first action's steps to the twin in order and step the physics through each."""
    for step in plan.actions[0].steps:
        if step.trajectory is not None:
            sim.command_trajectory(sim.time_ns, step.trajectory)
        if step.gripper is not None:
            sim.command_gripper(sim.time_ns, step.gripper)
        sim.step(round((step.duration_ns + SETTLE_S * 1e9) / sim.dt_ns))


def _grasped(plan: Plan) -> tuple[str, str]:
    """The object the plan's first action binds to a hand, and that hand."""
    binds = {name: hand for step in plan.actions[0].steps for name, hand in step.binds.items()}
    if len(binds) != 1:
        raise ValueError(f"plan {plan.plan_id!r}: its first action should grasp one object, binds {binds}")
    return next(iter(binds.items()))


def _in_hand_trigger(plan: Plan, observed: ObservedState, name: str, hand: str) -> Trigger:
    """The trigger the ``in_hand`` monitor sends for ``name`` in ``hand`` at the second action's start."""
    planned_in_hand = plan.actions[1].steps[0].expected_in_hand[name]
    seen = observed.objects[name]
    expected = compose(observed.end_effectors[hand], planned_in_hand)
    return Trigger(
        "in_hand",
        f"bench-{name}",
        bindings={"object": name, "hand": hand},
        observed={name: seen},
        expected={name: expected},
        offsets={name: offset(seen, expected)},
    )


def _request(policy: str, plan: Plan, trigger: Trigger) -> ReactionRequest:
    """A request for ``policy`` at the first step of the plan's second action."""
    action = plan.actions[1]
    return ReactionRequest(
        H, f"bench-{policy}", policy, plan.plan_id, plan.revision, action.id, action.steps[0].id, [trigger]
    )


def _slipped(sim: Sim, plan: Plan) -> tuple[ObservedState, WorldDescription, Trigger]:
    """The twin after the plan's first action ran and the grasped object slipped in the hand."""
    name, hand = _grasped(plan)
    _run_first_action(sim, plan)
    sim.inject(ObjectInHandOffset(name, Pose(position=Vec3(*(v / 1000 for v in IN_HAND_MM)))))
    sim.step(SLIP_STEPS)
    observed, world = sim.observe(H), sim.world(H)
    return observed, world, _in_hand_trigger(plan, observed, name, hand)


def _scene_policies(
    planner: _Recorded, sim: Sim, plan: Plan, plan_ms: float, reps: int
) -> dict[str, dict[str, Any]]:
    """Each policy's median time (ms) once the grasped object slipped in the hand, beside the full plan."""
    observed, world, trigger = _slipped(sim, plan)
    policies, figures = Policies(planner), {}
    for name in PLANNER_POLICIES:
        request = _request(name, plan, trigger)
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
        "request": (
            f"{IN_HAND_MM} mm in-hand slip (hand frame) of the object the plan's first action grasped, "
            "after that action ran in the twin; asked at the second action's first step with the "
            "in_hand monitor's trigger (observed, expected = hand · planned grasp, their offset)"
        ),
    }
    for name in PLANNER_POLICIES:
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
    planner = _Recorded()
    plans, collisions, ompl, policies = {}, {}, {}, {}
    for scene in SCENES:
        sim = _start(scene)
        observed, world, goal = sim.observe(H), sim.world(H), list(sim.scene.goal)
        plans[scene], plan = _plan_times(planner, observed, world, goal, reps)
        facts = planner.task.plan(observed, world, goal).facts
        grounding = planner.grounding(observed, world, facts)
        collisions[scene] = _collisions(grounding, checks, rng)
        ompl[scene] = _transits(grounding, transits, rng)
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
