"""The templates' steps on every scene's start: free, within limits, continuous, and where the scene says.

Each plan is replayed here independently of the planner: a fresh collision
scene of the observed world, objects attached to a hand from the step that
binds them and detached at the step that releases them, and every trajectory
re-checked along the curve the twin follows, twice as densely as the planner
checks it. The only contacts the replay allows are the ones an action makes on
purpose: its hand with the objects it names, and an object with what it rests
on or is plugged into while the action's preconditions say so.
"""

from __future__ import annotations

import numpy as np
import pytest

from common.messages import Action, Plan, Pose
from common.robot.transforms import pose_to_arrays, quat_angle, quat_rotate
from services.planner.errors import DomainError, GroundingError
from services.planner.scene_model import SceneModel
from services.planner.templates import TEMPLATES, load_template_params, template_for
from services.planner.templates.actions import ground
from services.planner.timing import DEFAULT_LIMITS, check_trajectory
from services.twin.scenes.coaster import BOTTLE_HALF_HEIGHT_M, COASTER_HALF_THICKNESS_M
from tests.services.planner.conftest import GOALS
from tests.services.twin.scripted import SIDE_GRASP, side_grasp

SCENES = list(GOALS)
GRASP_TOL_M = 0.003
"""The grasp step's commanded grasp site is this close to where the object's grasp point is."""
SUPPORTS = {"on", "connected"}
"""Predicates that say an object touches another at the start of an action."""
PLUG_DEPTH_M = 0.005
"""The plug is grasped this much deeper than its centre (tests/services/twin/test_tasks.py)."""
HANDOVER_AXES_APART_DEG = 60.0
"""The least angle between the giver's and the taker's hand axes as the taker grasps."""


def position(pose: Pose) -> np.ndarray:
    return pose_to_arrays(pose)[0]


def object_position(world, name: str) -> np.ndarray:
    return position(next(o for o in world.objects if o.name == name).pose)


def steps_of(plan: Plan):
    return [(action, step) for action in plan.actions for step in action.steps]


def contacts_on_purpose(action: Action, scene: SceneModel, arms) -> list[tuple[str, str]]:
    """Hand-object pairs of the action's arms and objects; support pairs its preconditions state."""
    args = list(action.args.values())
    objects = [a for a in args if a in scene.objects]
    pairs = [(o, arm) for o in objects for arm in args if arm in arms]
    pairs += [tuple(p.args) for p in action.preconditions if p.value and p.predicate in SUPPORTS]
    return pairs


def replay(planned, kinematics, step_rad: float = 0.005) -> list[tuple[str, object]]:
    """Every trajectory's check in the attach state it runs in, and each arm's joints at each step start."""
    observed, world, plan = planned
    scene = SceneModel(kinematics, world)
    arms = kinematics.description.arms
    arm_joints = {j for arm in arms.values() for j in arm.joints}
    joints = zip(observed.joints.names, observed.joints.positions, strict=True)
    q = scene.q_full({n: p for n, p in joints if n in arm_joints})
    checks = []
    for action in plan.actions:
        allowed = contacts_on_purpose(action, scene, arms)
        for a, b in allowed:
            scene.allow(a, b)
        for step in action.steps:
            if step.trajectory is not None:
                check = check_trajectory(step.trajectory, DEFAULT_LIMITS, scene, q, step_rad=step_rad)
                checks.append((step.id, check))
                index = [scene.model.idx_qs[scene.model.getJointId(j)] for j in step.trajectory.joint_names]
                q[index] = step.trajectory.points[-1].positions
            for obj, arm in step.binds.items():
                if obj in scene.attached:
                    scene.detach(obj, q)
                scene.attach(obj, arm, q)
            for obj in step.releases:
                scene.detach(obj, q)
        for a, b in allowed:
            scene.forbid(a, b)
    return checks


@pytest.mark.parametrize("scene", SCENES)
def test_every_trajectory_is_collision_free_and_within_limits_in_its_attach_state(scene, planned, kinematics):
    checks = replay(planned(scene), kinematics)
    assert checks
    for step_id, check in checks:
        assert check.collision is None, (step_id, str(check.collision))
        assert check.velocity_ratio <= 1.0 and check.acceleration_ratio <= 1.0, (step_id, check)
        assert check.samples > 10


@pytest.mark.parametrize("scene", SCENES)
def test_each_motion_starts_where_that_arm_last_stopped(scene, planned, kinematics):
    observed, _, plan = planned(scene)
    at = dict(zip(observed.joints.names, observed.joints.positions, strict=True))
    moves = 0
    for _, step in steps_of(plan):
        if step.trajectory is None:
            continue
        start = step.trajectory.points[0]
        assert start.t_ns == 0 and not any(start.velocities), step.id
        assert np.allclose(start.positions, [at[j] for j in step.trajectory.joint_names], atol=1e-9), step.id
        assert not any(step.trajectory.points[-1].velocities), f"{step.id} ends at rest"
        at.update(zip(step.trajectory.joint_names, step.trajectory.points[-1].positions, strict=True))
        moves += 1
    assert moves >= 3


@pytest.mark.parametrize("scene", SCENES)
def test_the_grasp_closes_where_the_scene_puts_the_object(scene, planned):
    _, world, plan = planned(scene)
    close = next(step for _, step in steps_of(plan) if step.binds)
    ((obj, arm),) = close.binds.items()
    depth = PLUG_DEPTH_M if obj == "plug" else 0.0
    expected = object_position(world, obj) + np.array([depth, 0.0, 0.0])
    ee = close.commanded_ee[arm]
    assert np.linalg.norm(position(ee) - expected) < GRASP_TOL_M, (position(ee), expected)
    assert quat_angle(pose_to_arrays(ee)[1], pose_to_arrays(Pose(orientation=SIDE_GRASP))[1]) < 0.02
    assert close.gripper is not None and close.gripper.opening == 0.0 and close.trajectory is None


@pytest.mark.parametrize("scene", ["coaster", "coaster_handover"])
def test_the_bottle_is_let_go_just_above_the_coaster_and_expected_standing_on_it(scene, planned):
    _, world, plan = planned(scene)
    place = plan.actions[-1]
    lower, opening, retreat = (
        next(s for s in place.steps if s.kind == k) for k in ("lower", "open", "retreat")
    )
    coaster = object_position(world, "coaster")
    standing = coaster[2] + COASTER_HALF_THICKNESS_M + BOTTLE_HALF_HEIGHT_M
    rest = position(retreat.expected_objects["bottle"])
    assert np.linalg.norm(rest[:2] - coaster[:2]) < 0.002, (rest, coaster)
    assert rest[2] == pytest.approx(standing, abs=0.002)
    in_hand = position(lower.expected_in_hand["bottle"])
    hand = position(lower.commanded_ee[place.args["a"]])
    assert hand[2] - standing > 0.01, "released above the coaster, not pressed into it"
    assert np.linalg.norm(in_hand) < 0.1
    assert opening.releases == ["bottle"] and opening.gripper.opening == 1.0


def test_the_hands_meet_at_the_handover_with_their_axes_wide_apart(planned):
    """The giver's loaded wrist sags and leans the bottle towards where its hand points; closing, the
    taker's jaws square a lean across their hand axis but not one along it, which the taker's own sag
    adds to once it holds the bottle. Axes at least 60° apart leave at most half of the lean."""
    _, _, plan = planned("coaster_handover")
    handover = next(a for a in plan.actions if a.name == "handover")
    giver, taker = handover.args["from"], handover.args["to"]
    bring = next(s for s in handover.steps if s.id.endswith(".bring"))
    close = next(s for s in handover.steps if s.binds)
    approach = load_template_params().approach_axis
    axes = [
        quat_rotate(pose_to_arrays(step.commanded_ee[arm])[1], approach)
        for step, arm in ((bring, giver), (close, taker))
    ]
    assert all(abs(axis[2]) < 0.02 for axis in axes), "both hands level (side grasps)"
    apart = np.degrees(np.arccos(np.clip(np.dot(*axes), -1.0, 1.0)))
    assert apart >= HANDOVER_AXES_APART_DEG, apart


def test_the_pour_rolls_the_cup_over_beside_and_above_the_opening(planned):
    _, world, plan = planned("pour")
    params = load_template_params().pour
    pour = plan.actions[1]
    roll = next(s for s in pour.steps if s.kind == "roll")
    ee = roll.commanded_ee["right"]
    spout = object_position(world, "target") + np.array(params.at)
    assert np.linalg.norm(position(ee) - spout) < 0.002
    final = side_grasp(params.yaw_deg, params.rolls_deg[-1])
    assert quat_angle(pose_to_arrays(ee)[1], [final.w, final.x, final.y, final.z]) < 0.02
    assert [s.kind for s in pour.steps] == ["transit", "roll", "dwell"]
    assert pour.steps[-1].duration_ns == round(params.dwell_s * 1e9)


def test_an_action_resumed_at_a_step_builds_only_the_steps_from_there_on_from_the_present_joints(
    hybrid, planned
):
    observed, world, plan = planned("pour")
    pour = plan.actions[1]
    grounding = hybrid.grounding(observed, world, observed.facts)
    start = grounding.q.copy()
    resumed = ground(grounding, pour, resume_at="a1.dwell")
    assert [s.id for s in resumed.steps] == ["a1.dwell"] and resumed.id == pour.id
    assert resumed.steps[0].duration_ns == pour.steps[-1].duration_ns
    np.testing.assert_array_equal(grounding.q, start)
    with pytest.raises(
        GroundingError, match=r"pour\(right, container, target\) .* no step a1.spill to resume at"
    ):
        ground(grounding, pour, resume_at="a1.spill")


def test_every_domain_action_has_a_template(symbolic):
    assert {a.name for a in symbolic.domain.actions} == set(TEMPLATES)


def test_an_action_without_a_template_and_a_bad_parameter_file_are_domain_errors(tmp_path):
    with pytest.raises(DomainError, match="'juggle' has no geometric template; templates: pick"):
        template_for("juggle")
    bad = tmp_path / "templates.toml"
    bad.write_text("[pick]\nstandof_m = 0.1\n")
    with pytest.raises(DomainError, match=r"templates.toml.*standof_m"):
        load_template_params(bad)
