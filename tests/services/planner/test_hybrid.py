"""The hybrid planner on every scene's start: complete plans, their annotations, refusals, and the twin.

The last test runs each plan open loop in the twin's own Sim (each step's
trajectory or gripper command sent in order, the physics stepped through its
duration) and asks the scene's outcome, measured physically: the plan is not
only valid on paper.
"""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from common.codec import decode, encode
from common.messages import MoveObject, ObjectDescription, Plan, Pose, Vec3
from common.robot.transforms import compose, inverse, pose_to_arrays
from services.planner.errors import GeometryError, GoalInCollisionError, GroundingError, NoSymbolicPlanError
from tests.services.planner.conftest import GOALS, H, observe
from tests.services.twin.scripted import grasp

SCENES = list(GOALS)
SETTLE_S = 0.1
"""The open-loop runner waits this long after each step before sending the next."""


def steps_of(plan: Plan):
    return [step for action in plan.actions for step in action.steps]


@pytest.mark.parametrize("scene", SCENES)
def test_each_scene_gets_a_complete_plan_with_grounded_actions(scene, planned):
    plan = planned(scene).plan
    assert plan.revision == 0 and plan.goal == GOALS[scene] and plan.plan_id == f"plan-{scene}"
    assert [a.id for a in plan.actions] == [f"a{i}" for i in range(len(plan.actions))]
    ids = [s.id for s in steps_of(plan)]
    assert len(set(ids)) == len(ids)
    for action in plan.actions:
        assert action.preconditions and action.effects and action.steps
        for step in action.steps:
            assert step.id.startswith(f"{action.id}.") and step.arm in step.commanded_ee
            assert (step.trajectory is None) != (step.gripper is None) or step.kind == "dwell"
            assert step.duration_ns > 0


@pytest.mark.parametrize("scene", SCENES)
def test_an_object_is_expected_bound_and_in_hand_from_its_grasp_to_its_release(scene, planned):
    _, _, plan = planned(scene)
    holder: dict[str, str] = {}
    for step in steps_of(plan):
        facts = set(map(str, step.expected_facts))
        for obj, arm in holder.items():
            if step.kind != "open" or obj not in step.releases:
                assert f"bound({obj}, {arm})" in facts, (step.id, facts)
                assert obj in step.expected_in_hand and obj not in step.expected_objects, step.id
        for obj in step.expected_objects:
            assert not any(f.startswith(f"bound({obj},") for f in facts), step.id
        holder.update(step.binds)
        for obj in step.releases:
            holder.pop(obj)
    assert any(step.binds for step in steps_of(plan))


def test_the_in_hand_transform_is_the_object_in_the_grasp_site_frame(planned):
    observed, _, plan = planned("coaster")
    lift = plan.actions[0].steps[-1]
    held = lift.expected_in_hand["bottle"]
    close = plan.actions[0].steps[2]
    expected = compose(inverse(close.commanded_ee["right"]), observed.objects["bottle"])
    assert np.allclose(pose_to_arrays(held)[0], pose_to_arrays(expected)[0], atol=1e-6)
    assert np.linalg.norm(pose_to_arrays(held)[0]) < 0.003, "grasped at its centre"


def test_the_pull_runs_the_disconnect_monitor_and_may_end_early(planned):
    _, _, plan = planned("plug")
    pull = plan.actions[1]
    assert pull.name == "pull"
    (step,) = pull.steps
    assert step.monitors == ["disconnect"] and step.may_end_early and step.arm == "right"
    assert "connected(plug, socket)" not in map(str, step.expected_facts)
    assert "bound(plug, right)" in map(str, step.expected_facts)
    travel = (
        pose_to_arrays(step.commanded_ee["right"])[0]
        - pose_to_arrays(plan.actions[0].steps[-1].commanded_ee["right"])[0]
    )
    assert travel == pytest.approx([-0.10, 0.0, 0.0], abs=0.002)
    assert all(not s.monitors for s in plan.actions[0].steps)


def test_a_coaster_out_of_reach_gets_a_handover_between_two_arms(planned):
    near, far = planned("coaster").plan, planned("coaster_handover").plan
    assert [a.name for a in near.actions] == ["pick", "place"]
    assert [a.name for a in far.actions] == ["pick", "handover", "place"]
    handover = far.actions[1]
    assert {s.arm for s in handover.steps} == {"left", "right"}
    assert [s.kind for s in handover.steps] == ["transit", "transit", "reach", "close", "open", "retreat"]
    assert handover.steps[3].binds == {"bottle": "left"} and not any(s.releases for s in handover.steps)
    assert far.actions[2].steps[0].arm == "left"
    assert not any(s.kind == "close" and s.arm == "left" for s in steps_of(near))


def test_a_plan_from_a_held_bottle_starts_from_the_hand(scene_start, hybrid):
    sim = scene_start("coaster_handover")
    grasp(sim, "bottle", "right")
    plan = hybrid.plan(*observe(sim), GOALS["coaster_handover"], header=H, plan_id="held")
    assert [a.name for a in plan.actions] == ["handover", "place"]
    first = plan.actions[0].steps[0]
    assert "bottle" in first.expected_in_hand and "bound(bottle, right)" in map(str, first.expected_facts)


def test_an_unreachable_goal_is_no_symbolic_plan(scene_start, hybrid):
    sim = scene_start("coaster")
    sim.inject(MoveObject("coaster", pose=Pose(position=Vec3(0.70, 0.55, -0.332))))
    sim.step(100)
    with pytest.raises(NoSymbolicPlanError, match="no arm reaches coaster"):
        hybrid.plan(*observe(sim), GOALS["coaster"], header=H, plan_id="far")


def test_a_blocked_approach_is_a_grounding_error_naming_the_action_and_the_step(scene_start, hybrid):
    observed, world = observe(scene_start("coaster"))
    bottle = pose_to_arrays(observed.objects["bottle"])[0]
    block = ObjectDescription(
        "crate", "box", [0.05, 0.12, 0.08], Pose(position=Vec3(*(bottle - [0.10, 0.0, 0.0]))), movable=False
    )
    blocked = msgspec.structs.replace(world, objects=[*world.objects, block])
    with pytest.raises(GroundingError) as caught:
        hybrid.plan(observed, blocked, GOALS["coaster"], header=H, plan_id="blocked")
    error = caught.value
    assert error.action == "pick(right, bottle, table)" and error.step == "a0.approach"
    assert isinstance(error.cause, GoalInCollisionError) and isinstance(error.cause, GeometryError)
    assert "crate" in str(error) and "a0.approach" in str(error)


@pytest.mark.parametrize("scene", SCENES)
def test_a_plan_survives_the_wire(scene, planned):
    plan = planned(scene).plan
    assert decode(encode(plan), Plan) == plan


def test_the_same_seed_gives_the_same_plan(scene_start, hybrid, planned):
    again = hybrid.plan(*observe(scene_start("coaster")), GOALS["coaster"], header=H, plan_id="plan-coaster")
    assert again == planned("coaster").plan


def run_open_loop(sim, plan: Plan) -> None:
    """Send each step's command at the sim's present time and step the physics through it."""
    for step in steps_of(plan):
        if step.trajectory is not None:
            sim.command_trajectory(sim.time_ns, step.trajectory)
        if step.gripper is not None:
            sim.command_gripper(sim.time_ns, step.gripper)
        sim.step(round((step.duration_ns + SETTLE_S * 1e9) / sim.dt_ns))
    sim.step(round(0.5e9 / sim.dt_ns))


@pytest.mark.parametrize("scene", SCENES)
def test_each_plan_run_open_loop_in_the_twin_achieves_the_scene(scene, scene_start, planned):
    plan = planned(scene).plan
    sim = scene_start(scene)
    run_open_loop(sim, plan)
    outcome = sim.outcome(H, final=True)
    assert outcome.success, outcome.measures
    facts = set(map(str, sim.observe(H).facts))
    assert {str(g) for g in GOALS[scene] if g.predicate == "on"} <= facts
