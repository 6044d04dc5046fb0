"""The reaction policies on states the twin really reaches: a plan run open loop in the scene's Sim up to
a step (its first action, or up to the grasp or the release), then a deviation (an object offset in the
hand, the coaster moved away, an obstacle) or none (geom.replan taking over in the middle of an action).

Every answer is re-checked here: each trajectory of the update is replayed in a collision scene built
from the observed state, densely along the curve the twin follows, within the joint limits, and each arm's
trajectories join up from its observed joints on.
"""

from __future__ import annotations

from typing import NamedTuple

import msgspec
import numpy as np
import pytest

from common.messages import (
    Fact,
    MoveObject,
    ObjectDescription,
    ObjectInHandOffset,
    ObservedState,
    Plan,
    PlanUpdate,
    Pose,
    ReactionRequest,
    Step,
    Trigger,
    Vec3,
    WorldDescription,
)
from common.plans import spliced
from common.robot.transforms import compose, inverse, pose_to_arrays, quat_rotate
from services.planner.errors import NotApplicableError
from services.planner.hybrid import HybridPlanner
from services.planner.policies import Policies
from services.planner.timing import check_trajectory
from tests.services.planner.conftest import H, observe
from tests.services.planner.test_hybrid import SETTLE_S

IN_HAND = Pose(position=Vec3(0.0, 0.0, 0.03))
"""The container slips 3 cm along the hand's z (hand frame) after the pick."""
BALL_M = 0.012
"""The radius of the obstacle put on the shifted path."""
FAR_LEFT_XY = (0.32, 0.32)
"""Where the coaster goes: only the left arm reaches it (the coaster_handover layout)."""


class Situation(NamedTuple):
    """A plan, the twin's state after its first action ran (plus a deviation), and the request there."""

    plan: Plan
    observed: ObservedState
    world: WorldDescription
    request: ReactionRequest


@pytest.fixture(scope="module")
def policies(hybrid) -> Policies:
    return Policies(hybrid)


def run_first_action(sim, plan: Plan) -> None:
    """Send the first action's steps to the Sim in order and step the physics through each."""
    run_through(sim, plan, plan.actions[0].steps[-1].id)


def run_through(sim, plan: Plan, step_id: str) -> None:
    """Send the plan's steps up to and including ``step_id`` to the Sim in order and step the physics
    through each."""
    steps = [s for a in plan.actions for s in a.steps]
    for step in steps[: [s.id for s in steps].index(step_id) + 1]:
        if step.trajectory is not None:
            sim.command_trajectory(sim.time_ns, step.trajectory)
        if step.gripper is not None:
            sim.command_gripper(sim.time_ns, step.gripper)
        sim.step(round((step.duration_ns + SETTLE_S * 1e9) / sim.dt_ns))


def request(policy: str, plan: Plan, triggers: list[Trigger] = ()) -> ReactionRequest:
    """A reaction at the start of the plan's second action."""
    action = plan.actions[1]
    return ReactionRequest(
        H, f"r-{policy}", policy, plan.plan_id, plan.revision, action.id, action.steps[0].id, list(triggers)
    )


@pytest.fixture
def slipped(scene_start, planned) -> Situation:
    """The pour scene with the container picked and then slipped in the hand; a geom.adapt request."""
    plan = planned("pour").plan
    sim = scene_start("pour")
    run_first_action(sim, plan)
    sim.inject(ObjectInHandOffset("container", IN_HAND))
    sim.step(100)
    observed, world = observe(sim)
    planned_in_hand = plan.actions[1].steps[0].expected_in_hand["container"]
    expected = compose(observed.end_effectors["right"], planned_in_hand)
    offset = pose_to_arrays(observed.objects["container"])[0] - pose_to_arrays(expected)[0]
    trigger = Trigger("in_hand_pose", "m-container", offsets={"container": Pose(position=Vec3(*offset))})
    return Situation(plan, observed, world, request("geom.adapt", plan, [trigger]))


@pytest.fixture
def coaster_moved(scene_start, planned) -> Situation:
    """The coaster scene with the bottle picked by the right arm, then the coaster moved far to the left."""
    plan = planned("coaster").plan
    sim = scene_start("coaster")
    run_first_action(sim, plan)
    z = pose_to_arrays(sim.observe(H).objects["coaster"])[0][2]
    sim.inject(MoveObject("coaster", pose=Pose(position=Vec3(*FAR_LEFT_XY, z))))
    sim.step(100)
    return Situation(plan, *observe(sim), request("geom.replan", plan))


@pytest.fixture
def grasped(scene_start, planned) -> Situation:
    """The coaster scene with the right hand closed on the bottle (the pick up to its close), and a
    geom.replan request at the pick's lift."""
    plan = planned("coaster").plan
    sim = scene_start("coaster")
    run_through(sim, plan, "a0.close")
    return Situation(plan, *observe(sim), replan_at(plan, "a0.lift"))


@pytest.fixture
def released(scene_start, planned) -> Situation:
    """The coaster scene with the bottle put down on the coaster and the hand opened, and a geom.replan
    request at the place's retreat."""
    plan = planned("coaster").plan
    sim = scene_start("coaster")
    run_through(sim, plan, "a1.open")
    return Situation(plan, *observe(sim), replan_at(plan, "a1.retreat"))


def replan_at(plan: Plan, step_id: str) -> ReactionRequest:
    """A geom.replan request at step ``step_id`` of ``plan``."""
    action = step_id.split(".")[0]
    return ReactionRequest(H, "r-replan", "geom.replan", plan.plan_id, plan.revision, action, step_id, [])


def starts_at_the_observed_joints(step: Step, observed: ObservedState) -> np.ndarray:
    """The first point of ``step``'s trajectory, asserted equal to the observed joints."""
    joints = dict(zip(observed.joints.names, observed.joints.positions, strict=True))
    start = np.array(step.trajectory.points[0].positions)
    np.testing.assert_allclose(start, [joints[j] for j in step.trajectory.joint_names], atol=1e-9)
    return start


def replay(hybrid: HybridPlanner, situation: Situation, update: PlanUpdate, world: WorldDescription) -> None:
    """Every trajectory of ``update`` joins the one before (per arm), is within limits and collision-free
    in the scene as the observed state has it, with what each hand then holds (an object taken up may
    touch what it rested on until its action ends, as in the plan)."""
    grounding = hybrid.grounding(situation.observed, world, situation.observed.facts)
    for action in update.actions:
        for step in action.steps:
            if step.trajectory is not None:
                motion = grounding.motions[step.arm]
                start = np.array(step.trajectory.points[0].positions)
                np.testing.assert_allclose(start, motion.arm_q(grounding.q), atol=1e-6, err_msg=step.id)
                check = check_trajectory(step.trajectory, grounding.limits, grounding.scene, grounding.q)
                assert check.ok, (step.id, check)
                grounding.q = motion.full(grounding.q, step.trajectory.points[-1].positions)
            for name, arm in step.binds.items():
                grounding.take_up(name, arm)
            for name in step.releases:
                grounding.let_go(name, grounding.pose_of(name))
        grounding.finish(action.effects)


def end_of(hybrid: HybridPlanner, step: Step) -> np.ndarray:
    return pose_to_arrays(hybrid.kinematics.fk(step.arm, step.trajectory.points[-1].positions))[0]


def with_ball_under_the_container(hybrid, situation: Situation, carry) -> WorldDescription:
    """``situation``'s world with a ball in the way of the container a third of the way along ``carry``
    (the shifted carry): 35 mm under its centre, which the unshifted motion's search can go around."""
    observed = situation.observed
    in_hand = compose(inverse(observed.end_effectors["right"]), observed.objects["container"])
    there = carry.points[len(carry.points) * 35 // 100].positions
    centre = pose_to_arrays(compose(hybrid.kinematics.fk("right", there), in_hand))[0]
    ball = Pose(position=Vec3(*(centre - [0.0, 0.0, 0.035])))
    obstacle = ObjectDescription("ball", "sphere", [BALL_M], ball, movable=False)
    return msgspec.structs.replace(situation.world, objects=[*situation.world.objects, obstacle])


def test_geom_replan_is_not_applicable_when_the_coaster_is_out_of_the_holding_arms_reach(
    policies, coaster_moved
):
    plan, observed, world, geom = coaster_moved
    with pytest.raises(NotApplicableError, match=r"geom.replan .*place\(right, bottle, coaster\) at step a1"):
        policies.answer(geom, plan, observed, world)


def test_geom_replan_after_the_grasp_lifts_the_bottle_from_where_the_hand_holds_it_and_places_it(
    hybrid, policies, grasped
):
    plan, observed, world, replan = grasped
    assert "bound(bottle, right)" in map(str, observed.facts)
    update = policies.answer(replan, plan, observed, world)
    assert (update.from_action, update.from_step, update.revision) == ("a0", "a0.lift", 1)
    assert [[s.id for s in a.steps] for a in update.actions] == [
        ["a0.lift"],
        ["a1.carry", "a1.lower", "a1.open", "a1.retreat"],
    ]
    (lift,) = update.actions[0].steps
    hand = pose_to_arrays(hybrid.kinematics.fk("right", starts_at_the_observed_joints(lift, observed)))[0]
    up = np.array([0.0, 0.0, hybrid.params.pick.lift_m])
    np.testing.assert_allclose(end_of(hybrid, lift), hand + up, atol=2e-3)
    replay(hybrid, grasped, update, world)
    assert [a.id for a in spliced(plan, update).actions] == ["a0", "a1"]


def test_geom_replan_at_the_lift_without_the_bottle_in_hand_is_not_applicable_naming_why(policies, planned):
    observed, world, plan = planned("coaster")
    reason = r"pick\(right, bottle, table\) at step a0.close: cannot resume at a0.lift: .* not have it bound"
    with pytest.raises(NotApplicableError, match=reason):
        policies.answer(replan_at(plan, "a0.lift"), plan, observed, world)


def test_geom_replan_after_the_release_backs_the_hand_off_and_leaves_the_bottle_where_it_stands(
    hybrid, policies, released
):
    plan, observed, world, replan = released
    assert "on(bottle, coaster)" in map(str, observed.facts)
    update = policies.answer(replan, plan, observed, world)
    assert (update.from_action, update.from_step) == ("a1", "a1.retreat")
    (retreat,) = update.actions[0].steps
    assert retreat.id == "a1.retreat" and not retreat.expected_in_hand
    assert retreat.expected_objects["bottle"] == observed.objects["bottle"]
    hand = hybrid.kinematics.fk("right", starts_at_the_observed_joints(retreat, observed))
    back = -hybrid.params.place.retreat_m * quat_rotate(pose_to_arrays(hand)[1], hybrid.params.approach_axis)
    np.testing.assert_allclose(end_of(hybrid, retreat), pose_to_arrays(hand)[0] + back, atol=2e-3)
    replay(hybrid, released, update, world)


def test_symb_replan_hands_the_bottle_over_with_a_plan_valid_for_both_arms(hybrid, policies, coaster_moved):
    plan, observed, world, geom = coaster_moved
    symb = msgspec.structs.replace(geom, request_id="r-symb", policy="symb.replan")
    update = policies.answer(symb, plan, observed, world)
    assert (update.from_action, update.from_step) == ("a1", "a1.carry")
    assert (update.base_revision, update.revision, update.policy) == (0, 1, "symb.replan")
    assert [a.name for a in update.actions] == ["handover", "place"]
    handover, place = update.actions
    assert {s.arm for s in handover.steps if s.trajectory} == {"left", "right"}
    assert any(s.binds == {"bottle": "left"} for s in handover.steps)
    assert place.args["a"] == "left" and place.steps[-2].releases == ["bottle"]
    replay(hybrid, coaster_moved, update, world)
    assert [a.id for a in spliced(plan, update).actions] == ["a0", "r1.a0", "r1.a1"]


def test_symb_replan_hands_over_when_the_holding_arm_reaches_the_coaster_but_the_other_hand_is_in_the_way(
    hybrid, policies, scene_start, planned
):
    """The reach table says both arms reach a coaster moved 9 cm toward the left arm, but every way the
    right arm places there hits the left hand: the task is planned again without that reach."""
    plan = planned("coaster").plan
    sim = scene_start("coaster")
    start = pose_to_arrays(sim.observe(H).objects["coaster"])[0]
    run_first_action(sim, plan)
    sim.inject(MoveObject("coaster", pose=Pose(position=Vec3(start[0] - 0.02, start[1] + 0.09, start[2]))))
    sim.step(100)
    observed, world = observe(sim)
    derived = hybrid.task.derived_facts(observed, world)[0]
    assert Fact("reachable", ("right", "coaster")) in derived, (
        "the reach table alone would keep the right arm"
    )
    update = policies.answer(request("symb.replan", plan), plan, observed, world)
    assert [(a.name, a.args.get("a") or a.args.get("to")) for a in update.actions] == [
        ("handover", "left"),
        ("place", "left"),
    ]
    replay(hybrid, Situation(plan, observed, world, request("symb.replan", plan)), update, world)


def test_an_obstacle_on_the_shifted_path_stops_geom_adapt_and_geom_replan_goes_around_it(
    hybrid, policies, slipped
):
    plan, observed, world, adapt = slipped
    carry = policies.answer(adapt, plan, observed, world).actions[0].steps[0].trajectory
    blocked = with_ball_under_the_container(hybrid, slipped, carry)
    with pytest.raises(NotApplicableError, match=r"geom.adapt: step a1.carry .* collides: .*ball"):
        policies.answer(adapt, plan, observed, blocked)
    replan = msgspec.structs.replace(adapt, request_id="r-replan", policy="geom.replan")
    update = policies.answer(replan, plan, observed, blocked)
    assert [s.id for s in update.actions[0].steps] == ["a1.carry", "a1.roll", "a1.dwell"]
    replay(hybrid, slipped, update, blocked)


def test_a_request_for_another_revision_action_or_step_is_not_applicable_naming_it(policies, slipped):
    plan, observed, world, adapt = slipped
    cases = {
        "revision 3": msgspec.structs.replace(adapt, revision=3),
        "no action 'a9'; actions: a0, a1": msgspec.structs.replace(adapt, action_id="a9"),
        "no step 'a1.fly'; steps: a1.carry, a1.roll, a1.dwell": msgspec.structs.replace(
            adapt, step_id="a1.fly"
        ),
        "no trigger of the request states one": msgspec.structs.replace(adapt, triggers=[]),
        "not 'exec.halt'": msgspec.structs.replace(adapt, policy="exec.halt"),
    }
    for reason, wrong in cases.items():
        with pytest.raises(NotApplicableError, match=reason):
            policies.answer(wrong, plan, observed, world)
