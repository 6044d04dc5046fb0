"""The collision world on the real scenes: home is free, contacts are named, held objects follow the hand."""

from __future__ import annotations

import msgspec
import numpy as np
import pinocchio as pin
import pytest

from common.messages import Header, Pose, Vec3, WorldDescription
from services.planner.errors import GeometryError, MalformedObjectError, UnknownBodyError
from services.planner.scene_model import SceneModel
from services.twin.scenes import SCENES
from services.twin.scenes.base import TABLE_TOP_Z
from tests.services.twin.scripted import SIDE_GRASP

H = Header(robot="sim", seq=0, stamp_ns=0)


def world_of(scene_start, scene: str) -> WorldDescription:
    return scene_start(scene).world(H)


def position(world: WorldDescription, name: str) -> np.ndarray:
    p = next(o for o in world.objects if o.name == name).pose.position
    return np.array([p.x, p.y, p.z])


def hand_joints(
    model: SceneModel, point, arm: str = "right", *, orientation: bool = True
) -> dict[str, float]:
    """``arm``'s joint values putting its grasp site at ``point`` in a side grasp (IK must succeed)."""
    pose = Pose(position=Vec3(*(float(v) for v in point)), orientation=SIDE_GRASP)
    result = model.kin.solve_ik(arm, pose, orientation=orientation)
    assert result.success, result
    return dict(zip(model.kin.description.arm(arm).joints, result.q, strict=True))


def hand_q(model: SceneModel, point, arm: str = "right", *, orientation: bool = True) -> np.ndarray:
    """Full q (the other arm at home) with ``arm``'s grasp site at ``point``."""
    return model.q_full(hand_joints(model, point, arm, orientation=orientation))


def owners(contacts) -> set[frozenset[str]]:
    return {frozenset((c.a, c.b)) for c in contacts}


@pytest.mark.parametrize("scene", list(SCENES))
def test_the_home_pose_is_collision_free_in_every_scene(scene, scene_start, kinematics):
    model = SceneModel(kinematics, world_of(scene_start, scene))
    home = model.q_full()
    assert not model.in_collision(home), model.describe(home)
    assert model.collisions(home) == []
    assert set(model.objects) == {o.name for o in world_of(scene_start, scene).objects}


def test_self_pairs_span_both_arms_and_skip_adjacent_links_and_the_hands_own_parts(kinematics):
    model = SceneModel(kinematics)
    names = {frozenset(model._pair_names(i, j)) for i, j in model._self_pairs}
    assert frozenset(("openarm_left_link6", "openarm_right_link6")) in names
    assert frozenset(("openarm_right_link2", "openarm_right_link6")) in names
    assert frozenset(("openarm_right_link3", "openarm_right_link4")) not in names, "adjacent links"
    assert frozenset(("openarm_right_ee_inner_finger", "openarm_right_ee_outer_finger")) not in names


def test_a_hand_below_the_table_top_is_a_collision_naming_the_table(scene_start, kinematics):
    model = SceneModel(kinematics, world_of(scene_start, "coaster"))
    q = hand_q(model, (0.35, -0.35, TABLE_TOP_Z + 0.01), orientation=False)
    assert model.in_collision(q)
    hits = model.collisions(q)
    assert any("table" in (c.a, c.b) and c.distance_m < 0 for c in hits), hits
    assert "table" in model.describe(q)


def test_a_palm_pushed_into_an_object_names_it_until_the_hand_is_allowed_to_touch_it(scene_start, kinematics):
    world = world_of(scene_start, "coaster")
    model = SceneModel(kinematics, world)
    grasp = hand_q(model, position(world, "bottle"))
    assert not model.in_collision(grasp), "open jaws around the bottle touch nothing"
    pushed = hand_q(model, position(world, "bottle") + np.array([0.04, 0.0, 0.0]))
    assert frozenset(("openarm_right_ee_base_link", "bottle")) in owners(model.collisions(pushed))
    model.allow("bottle", "right")
    assert not model.in_collision(pushed), model.describe(pushed)
    model.forbid("bottle", "right")
    assert model.in_collision(pushed)


def test_a_held_object_moves_with_the_hand_and_stays_where_it_is_let_go(scene_start, kinematics):
    world = world_of(scene_start, "coaster")
    model = SceneModel(kinematics, world)
    bottle = position(world, "bottle")
    grasp = hand_q(model, bottle)
    model.attach("bottle", "right", grasp)
    assert model.attached == {"bottle": "right"}
    assert owners(model.collisions(grasp)) == {frozenset(("table", "bottle"))}, "held, it rests on the table"
    model.allow("bottle", "table")
    assert not model.in_collision(grasp)
    model.forbid("bottle", "table")
    lifted = hand_q(model, bottle + np.array([0.0, 0.0, 0.10]))
    assert not model.in_collision(lifted), model.describe(lifted)
    lowered = hand_q(model, bottle - [0.0, 0.0, 0.03])
    assert frozenset(("table", "bottle")) in owners(model.collisions(lowered))

    palm_into_lifted_bottle = hand_q(model, bottle + np.array([0.04, 0.0, 0.10]))
    model.detach("bottle", lifted)
    assert model.attached == {}
    assert frozenset(("openarm_right_ee_base_link", "bottle")) in owners(
        model.collisions(palm_into_lifted_bottle)
    ), "the bottle stayed up where it was let go"


def test_an_attached_object_hits_the_other_arm(scene_start, kinematics):
    world = world_of(scene_start, "coaster")
    model = SceneModel(kinematics, world)
    bottle = position(world, "bottle")
    held_up = bottle + np.array([0.0, 0.0, 0.10])
    right = hand_joints(model, held_up)
    model.attach("bottle", "right", model.q_full(right), in_hand=Pose())
    assert not model.in_collision(model.q_full(right))
    q = model.q_full(right | hand_joints(model, held_up, "left", orientation=False))
    hits = owners(model.collisions(q))
    assert any("bottle" in pair and any(n.startswith("openarm_left") for n in pair) for pair in hits), hits


def test_compound_objects_collide_part_by_part(scene_start, kinematics):
    world = world_of(scene_start, "pour")
    target = next(o for o in world.objects if o.name == "target")
    model = SceneModel(kinematics, world)
    assert len(model._objects["target"]) == len(target.parts) > 1
    wall = position(world, "target") + np.array([-0.08, 0.0, 0.0])
    q = hand_q(model, wall, orientation=False)
    assert "target" in {name for c in model.collisions(q) for name in (c.a, c.b)}


def test_checks_are_counted(scene_start, kinematics):
    """Counted, so `rtamp bench planner` can give their rate."""
    model = SceneModel(kinematics, world_of(scene_start, "pour"))
    q, before = model.q_full(), model.checks
    for _ in range(200):
        model.in_collision(q)
    assert model.checks - before == 200


def test_unknown_objects_and_bad_requests_are_named(scene_start, kinematics):
    model = SceneModel(kinematics, world_of(scene_start, "plug"))
    with pytest.raises(UnknownBodyError, match=r"no object 'cup'.*plug.*socket"):
        model.attach("cup", "right", model.q_full())
    with pytest.raises(GeometryError, match="not held"):
        model.detach("plug", model.q_full())
    with pytest.raises(UnknownBodyError, match="'shelf'"):
        model.allow("shelf", "right")


def test_an_object_without_a_collision_shape_is_refused_naming_it(scene_start, kinematics):
    world = world_of(scene_start, "plug")
    flat = msgspec.structs.replace(world.objects[0], shape="box", size=[0.1, 0.1, 0.0])
    with pytest.raises(
        MalformedObjectError, match=rf"object '{flat.name}' .*box needs 3 positive size values"
    ):
        SceneModel(kinematics, msgspec.structs.replace(world, objects=[flat, *world.objects[1:]]))
    odd = msgspec.structs.replace(world.objects[0], shape="torus", size=[0.1])
    with pytest.raises(MalformedObjectError, match="shape 'torus' has no collision primitive"):
        SceneModel(kinematics, msgspec.structs.replace(world, objects=[odd, *world.objects[1:]]))


def random_q(model: SceneModel, rng: np.random.Generator) -> np.ndarray:
    """Both arms at random joint values within their limits."""
    joints = {}
    for side, arm in model.kin.description.arms.items():
        lower, upper = np.array(model.kin.joint_limits(side)).T
        joints |= dict(zip(arm.joints, rng.uniform(lower, upper), strict=True))
    return model.q_full(joints)


def test_where_only_the_hulls_touch_the_meshes_decide(scene_start, kinematics):
    """The quick check (convex hulls first) gives the meshes' verdict at random configurations, the
    bottle in the right hand, also where the hulls touch and the meshes do not."""
    world = world_of(scene_start, "coaster")
    model = SceneModel(kinematics, world)
    model.attach("bottle", "right", hand_q(model, position(world, "bottle")))
    _, hulls = model._synced()
    rng = np.random.default_rng(7)
    free = colliding = only_hulls = 0
    for k in range(3000):
        q = random_q(model, rng)
        touching = pin.computeCollisions(model.model, model.data, hulls, q, True)
        if touching or k % 10 == 0:
            exact = bool(model.collisions(q))
            assert model.in_collision(q) == exact, model.describe(q)
            assert touching or not exact, "a hull contains its mesh"
            free, colliding = free + (not exact), colliding + exact
            only_hulls += touching and not exact
        if only_hulls and free > 20 and colliding > 20:
            break
    assert only_hulls, "no configuration of the sample had hulls touching and meshes apart"


def test_a_path_names_its_first_colliding_sample_and_leaves_every_pair_checked_after(scene_start, kinematics):
    model = SceneModel(kinematics, world_of(scene_start, "coaster"))
    above, into = (hand_q(model, (0.35, -0.35, TABLE_TOP_Z + dz), orientation=False) for dz in (0.15, -0.02))
    right = model.kin.description.arm("right").joints
    columns = [model.model.idx_qs[model.model.getJointId(j)] for j in right]
    samples = above[columns] + np.linspace(0.0, 1.0, 40)[:, None] * (into[columns] - above[columns])
    left_in_table = hand_q(model, (0.35, 0.35, TABLE_TOP_Z - 0.02), "left", orientation=False)
    first = model.first_collision(above, columns, samples)
    assert model.in_collision(left_in_table), "pairs the right arm's path does not move count again after it"
    singly = []
    for sample in samples:
        q = above.copy()
        q[columns] = sample
        singly.append(model.in_collision(q))
    assert first == singly.index(True) > 0
    assert model.first_collision(above, columns, samples[:first]) is None
    assert model.in_collision(left_in_table)


def test_a_path_that_lowers_a_held_object_into_the_table_is_caught_where_the_object_touches(
    scene_start, kinematics
):
    """The held object moves with the arm's joints, so its pairs stay on after the first sample."""
    world = world_of(scene_start, "coaster")
    model = SceneModel(kinematics, world)
    bottle = position(world, "bottle")
    up, down = (hand_q(model, bottle + np.array([0.0, 0.0, dz])) for dz in (0.10, -0.03))
    model.attach("bottle", "right", hand_q(model, bottle))  # grasped where it stands, then carried up
    columns = [
        model.model.idx_qs[model.model.getJointId(j)] for j in model.kin.description.arm("right").joints
    ]
    samples = up[columns] + np.linspace(0.0, 1.0, 40)[:, None] * (down[columns] - up[columns])
    singly = []
    for sample in samples:
        q = up.copy()
        q[columns] = sample
        singly.append(frozenset(("table", "bottle")) in owners(model.collisions(q)))
    assert not singly[0] and any(singly), "the bottle starts above the table and ends in it"
    assert model.first_collision(up, columns, samples) == singly.index(True)
