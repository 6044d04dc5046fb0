"""geom.adapt: the rest of the path corrected for an object that slipped in the hand or a moved support.

Every update is replayed in the scene as the observed state has it (joins, limits, collisions with what
each hand holds); where the object ends up at each step is computed from the update's joints by FK.
"""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from common.messages import (
    Fact,
    MoveObject,
    ObjectInHandOffset,
    Plan,
    Pose,
    Quat,
    ReactionRequest,
    Trigger,
    Vec3,
)
from common.robot.transforms import compose, inverse, pose_to_arrays, quat_angle
from services.planner.errors import NotApplicableError
from services.planner.policies import Policies
from tests.services.planner.conftest import GOALS, H, observe
from tests.services.planner.test_policies import Situation, replay, request, run_first_action, run_through

TILT = Quat(0.9962, 0.0, 0.0872, 0.0)
"""About 10 degrees about the hand's y."""


@pytest.fixture(scope="module")
def policies(hybrid) -> Policies:
    return Policies(hybrid)


def object_at_end(hybrid, step, in_hand: Pose) -> Pose:
    """Where the held object is when ``step``'s trajectory ends, held ``in_hand``."""
    return compose(hybrid.kinematics.fk(step.arm, step.trajectory.points[-1].positions), in_hand)


def assert_same_pose(a: Pose, b: Pose, metres: float, radians: float, what: str) -> None:
    (pa, qa), (pb, qb) = pose_to_arrays(a), pose_to_arrays(b)
    assert np.linalg.norm(pa - pb) <= metres, (what, pa, pb)
    assert quat_angle(qa, qb) <= radians, (what, qa, qb)


def in_hand_trigger(plan: Plan, observed, name: str = "container", arm: str = "right") -> Trigger:
    """What the in_hand monitor states: the object's observed pose and where the planned grasp puts it."""
    planned = plan.actions[1].steps[0].expected_in_hand[name]
    expected = compose(observed.end_effectors[arm], planned)
    seen = observed.objects[name]
    offset = pose_to_arrays(seen)[0] - pose_to_arrays(expected)[0]
    return Trigger(
        "in_hand",
        f"m-{name}",
        {"object": name, "hand": arm},
        offsets={name: Pose(position=Vec3(*offset))},
        observed={name: seen},
        expected={name: expected},
    )


@pytest.fixture
def slid_and_tilted(scene_start, planned) -> Situation:
    """The pour scene after the pick, the container 3 cm along the hand's z and tilted 10 degrees in it."""
    plan = planned("pour").plan
    sim = scene_start("pour")
    run_first_action(sim, plan)
    sim.inject(ObjectInHandOffset("container", Pose(position=Vec3(0.0, 0.0, 0.03), orientation=TILT)))
    sim.step(100)
    observed, world = observe(sim)
    return Situation(plan, observed, world, request("geom.adapt", plan, [in_hand_trigger(plan, observed)]))


def test_the_container_follows_its_planned_path_although_it_slipped_and_tilted_in_the_hand(
    hybrid, policies, slid_and_tilted
):
    plan, observed, world, adapt = slid_and_tilted
    update = policies.answer(adapt, plan, observed, world)
    assert (update.from_action, update.from_step) == ("a1", "a1.carry")
    held = compose(inverse(observed.end_effectors["right"]), observed.objects["container"])
    new_steps = [s for a in update.actions for s in a.steps]
    old_steps = {s.id: s for a in plan.actions for s in a.steps}
    moved = 0
    for step in new_steps:
        old = old_steps[step.id]
        if step.trajectory is None or step.arm != "right" or "container" not in old.expected_in_hand:
            continue
        planned = object_at_end(hybrid, old, old.expected_in_hand["container"])
        assert_same_pose(object_at_end(hybrid, step, held), planned, 2e-3, 0.02, step.id)
        assert_same_pose(step.expected_in_hand["container"], held, 1e-4, 1e-3, step.id)
        moved += 1
    assert moved >= 2
    replay(hybrid, slid_and_tilted, update, world)


@pytest.fixture
def off_centre_mid_carry(scene_start, planned) -> Situation:
    """The coaster scene 1.4 s into the carry, the bottle held 7 mm off-centre, the arm held there while
    the reaction is asked for: the arm is far from the carry's first point."""
    plan = planned("coaster").plan
    sim = scene_start("coaster")
    run_first_action(sim, plan)
    sim.inject(ObjectInHandOffset("bottle", Pose(position=Vec3(0.007, 0.0, 0.0))))
    sim.command_trajectory(sim.time_ns, plan.actions[1].steps[0].trajectory)
    sim.step(round(1.4e9 / sim.dt_ns))
    sim.hold()
    sim.step(50)
    observed, world = observe(sim)
    trigger = in_hand_trigger(plan, observed, "bottle")
    return Situation(plan, observed, world, request("geom.adapt", plan, [trigger]))


def test_an_offset_seen_well_into_the_carry_corrects_the_rest_of_it_from_where_the_arm_is(
    hybrid, policies, off_centre_mid_carry
):
    plan, observed, world, adapt = off_centre_mid_carry
    carry = plan.actions[1].steps[0]
    joints = dict(zip(observed.joints.names, observed.joints.positions, strict=True))
    now = np.array([joints[name] for name in carry.trajectory.joint_names])
    assert np.abs(now - carry.trajectory.points[0].positions).max() > 0.3
    update = policies.answer(adapt, plan, observed, world)
    assert (update.from_action, update.from_step) == ("a1", "a1.carry")
    new_carry, lower = update.actions[0].steps[:2]
    assert new_carry.duration_ns < carry.duration_ns
    held = compose(inverse(observed.end_effectors["right"]), observed.objects["bottle"])
    for new, old in ((new_carry, carry), (lower, plan.actions[1].steps[1])):
        planned = object_at_end(hybrid, old, old.expected_in_hand["bottle"])
        assert_same_pose(object_at_end(hybrid, new, held), planned, 2e-3, 0.02, new.id)
    replay(hybrid, off_centre_mid_carry, update, world)


def coaster_trigger(observed, before: Pose) -> Trigger:
    """What the object_localization monitor states: the coaster seen away from where the plan has it."""
    return Trigger(
        "object_localization",
        "m-coaster",
        {"object": "coaster"},
        observed={"coaster": observed.objects["coaster"]},
        expected={"coaster": before},
    )


@pytest.fixture
def coaster_moved(hybrid, scene_start) -> tuple[Situation, np.ndarray]:
    """The coaster scene planned to put the bottle on the coaster and the arm home; after the pick the
    coaster moved by ``delta``; the object_localization trigger for it, at the place."""
    sim = scene_start("coaster")
    observed, world = observe(sim)
    goal = [*GOALS["coaster"], Fact("at_home", ("right",))]
    plan = hybrid.plan(observed, world, goal, header=H, plan_id="plan-coaster-home")
    assert [a.name for a in plan.actions] == ["pick", "place", "home"]
    run_first_action(sim, plan)
    before = sim.observe(H).objects["coaster"]
    delta = np.array([0.03, -0.02, 0.0])
    sim.inject(MoveObject("coaster", delta=Vec3(*delta)))
    sim.step(100)
    observed, world = observe(sim)
    trigger = coaster_trigger(observed, before)
    return Situation(plan, observed, world, request("geom.adapt", plan, [trigger])), delta


def test_a_moved_coaster_is_followed_by_the_hand_that_places_the_bottle_on_it(
    hybrid, policies, coaster_moved
):
    situation, delta = coaster_moved
    plan, observed, world, adapt = situation
    update = policies.answer(adapt, plan, observed, world)
    place = update.actions[0]
    old = {s.id: s for s in plan.actions[1].steps}
    lower = next(s for s in place.steps if s.id.endswith("lower"))
    moved = (
        pose_to_arrays(lower.commanded_ee["right"])[0]
        - pose_to_arrays(old[lower.id].commanded_ee["right"])[0]
    )
    np.testing.assert_allclose(moved, delta, atol=2e-3)
    release = next(s for s in place.steps if s.releases == ["bottle"])
    after = place.steps[place.steps.index(release) + 1]
    bottle = pose_to_arrays(after.expected_objects["bottle"])[0]
    planned = pose_to_arrays(old[after.id].expected_objects["bottle"])[0]
    np.testing.assert_allclose(bottle - planned, delta, atol=2e-3)
    assert_same_pose(after.expected_objects["coaster"], observed.objects["coaster"], 1e-9, 1e-9, "coaster")
    replay(hybrid, situation, update, world)


def test_a_coaster_moved_while_the_gripper_closes_is_followed_from_the_grasp_on(
    hybrid, policies, scene_start, planned
):
    plan = planned("coaster").plan
    sim = scene_start("coaster")
    run_through(sim, plan, "a0.reach")
    before = sim.observe(H).objects["coaster"]
    sim.inject(MoveObject("coaster", delta=Vec3(0.04, 0.03, 0.0)))
    sim.step(50)
    observed, world = observe(sim)
    trigger = coaster_trigger(observed, before)
    close = ReactionRequest(H, "r-close", "geom.adapt", plan.plan_id, 0, "a0", "a0.close", [trigger])
    update = policies.answer(close, plan, observed, world)
    assert [[s.id for s in a.steps] for a in update.actions] == [
        ["a0.close", "a0.lift"],
        ["a1.carry", "a1.lower", "a1.open", "a1.retreat"],
    ]
    lower = update.actions[1].steps[1]
    moved = (
        pose_to_arrays(lower.commanded_ee["right"])[0]
        - pose_to_arrays(plan.actions[1].steps[1].commanded_ee["right"])[0]
    )
    np.testing.assert_allclose(moved, [0.04, 0.03, 0.0], atol=2e-3)
    replay(hybrid, Situation(plan, observed, world, close), update, world)


def test_a_bottle_seen_moved_before_the_grasp_is_followed_until_taken_up_and_then_placed_as_planned(
    hybrid, policies, scene_start, planned
):
    plan = planned("coaster").plan
    pick = plan.actions[0]
    close = next(i for i, s in enumerate(pick.steps) if s.kind == "close")
    sim = scene_start("coaster")
    run_through(sim, plan, pick.steps[close - 1].id)
    before = sim.observe(H).objects["bottle"]
    sim.inject(MoveObject("bottle", delta=Vec3(0.0, 0.004, 0.0)))
    sim.step(50)
    observed, world = observe(sim)
    seen = Trigger(
        "object_localization",
        "m-bottle",
        {"object": "bottle"},
        observed={"bottle": observed.objects["bottle"]},
        expected={"bottle": before},
    )
    adapt = ReactionRequest(H, "r-seen", "geom.adapt", plan.plan_id, 0, pick.id, pick.steps[close].id, [seen])
    update = policies.answer(adapt, plan, observed, world)
    new, old = update.actions[0].steps[-1], pick.steps[-1]
    moved = pose_to_arrays(new.commanded_ee["right"])[0] - pose_to_arrays(old.commanded_ee["right"])[0]
    np.testing.assert_allclose(moved, [0.0, 0.004, 0.0], atol=1e-3)
    assert update.actions[1].steps[-1] == plan.actions[1].steps[-1]
    replay(hybrid, Situation(plan, observed, world, adapt), update, world)


def test_the_transit_home_blends_back_onto_the_planned_joints(policies, coaster_moved):
    situation, _ = coaster_moved
    plan, observed, world, adapt = situation
    home = policies.answer(adapt, plan, observed, world).actions[-1]
    assert home.name == "home"
    (new,), (old,) = (a.steps for a in (home, plan.actions[-1]))
    assert new.trajectory.points[0].positions != old.trajectory.points[0].positions
    np.testing.assert_allclose(
        new.trajectory.points[-1].positions, old.trajectory.points[-1].positions, atol=1e-9
    )


def test_no_offset_of_a_held_or_free_object_is_not_applicable_naming_what_the_triggers_said(
    policies, slid_and_tilted
):
    plan, observed, world, adapt = slid_and_tilted
    elsewhere = Trigger("in_hand", "m", offsets={"nothing": Pose()})
    with pytest.raises(
        NotApplicableError, match=r"no trigger of the request states one \(objects named: none\)"
    ):
        policies.answer(msgspec.structs.replace(adapt, triggers=[elsewhere]), plan, observed, world)
