"""Scenes: each builds from its seed, the same seed gives the same world, granules settle, objects stand."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from common.errors import ConfigError
from common.messages import Pose, Vec3
from common.robot import load_robot
from services.twin.scenes import SCENES, build_scene, scene_goal
from services.twin.scenes.base import TABLE_TOP_Z
from tests.services.twin.scripted import kinematics

EXPECTED = {
    "pour": ({"table", "container", "target"}, {"table", "target"}),
    "coaster": ({"table", "bottle", "coaster"}, {"table", "coaster"}),
    "coaster_handover": ({"table", "bottle", "coaster"}, {"table", "coaster"}),
    "plug": ({"table", "socket", "plug"}, {"table"}),
}


def settle(scene, seconds: float) -> mujoco.MjData:
    data = mujoco.MjData(scene.model)
    mujoco.mj_step(scene.model, data, round(seconds / scene.model.opt.timestep))
    return data


def start_state(scene) -> np.ndarray:
    """Everything the seed may change: start poses and the plug release forces."""
    forces = [link.release_force_n for link in scene.plugs]
    return np.concatenate([scene.model.qpos0, scene.model.body_pos.ravel(), forces])


def test_the_registry_holds_the_four_scenes():
    assert set(SCENES) == set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_scene_names_its_objects_and_surfaces(name):
    scene = build_scene(name, 0, None)
    objects, surfaces = EXPECTED[name]
    assert set(scene.objects) == objects
    assert set(scene.surfaces) == surfaces
    assert "table" not in scene.movable
    for obj in scene.objects:
        assert scene.model.body(obj).id > 0


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_same_seed_same_world_other_seed_other_world(name):
    a, b, c = build_scene(name, 7, None), build_scene(name, 7, None), build_scene(name, 8, None)
    assert np.array_equal(start_state(a), start_state(b))
    assert not np.array_equal(start_state(a), start_state(c))


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_each_scene_asks_for_true_goal_facts_about_its_own_objects(name):
    goal = scene_goal(name)
    assert goal and goal == build_scene(name, 3, None).goal, "the goal does not depend on the seed"
    assert all(fact.value for fact in goal)
    assert {arg for fact in goal for arg in fact.args} <= set(build_scene(name, 0, None).objects)


def test_unknown_scene_is_refused_listing_the_scenes():
    with pytest.raises(ConfigError, match=r"unknown scene 'kitchen'; known scenes: pour, coaster"):
        build_scene("kitchen", 0, None)


def test_granules_settle_inside_the_container():
    scene = build_scene("pour", 3, None)
    data = settle(scene, 0.5)
    ids = [scene.model.body(g).id for g in scene.granules]
    inside = scene.outcome.container.contains(scene.model, data, data.xpos[ids])
    assert len(scene.granules) == 50
    assert inside.sum() >= 48
    assert np.abs(data.qvel).max() < 0.5, "settled: nothing still falling"


@pytest.mark.parametrize("name", ["coaster", "coaster_handover", "plug"])
def test_objects_stay_where_they_start(name):
    scene = build_scene(name, 0, None)
    data = settle(scene, 1.0)
    for obj in scene.movable:
        start = np.asarray(scene.objects[obj].pos)
        assert np.linalg.norm(data.body(obj).xpos - start) < 0.002, obj
        assert data.body(obj).xmat[8] > 0.999, f"{obj} tilted"


def test_objects_are_within_reach_and_on_the_table():
    """docs/architecture.md §8: objects belong in x 0.2-0.45 m, |y| <= 0.4 m, on a table 0.335 m below."""
    for name in EXPECTED:
        scene = build_scene(name, 0, None)
        for obj in scene.movable:
            x, y, z = scene.objects[obj].pos
            assert 0.2 <= x <= 0.45 and abs(y) <= 0.4, (name, obj)
            bottom = z - scene.objects[obj].half_extents()[2]
            assert bottom == pytest.approx(TABLE_TOP_Z, abs=1e-9) or obj == "plug", (name, obj)


def test_world_description_parts_match_the_compiled_geoms():
    scene = build_scene("pour", 0, None)
    container = scene.objects["container"].describe(scene.objects["container"].start_pose())
    assert container.shape == "compound"
    assert len(container.parts) == scene.model.body("container").geomnum[0]
    assert container.size == pytest.approx([0.029, 0.029, 0.045])
    bottle = build_scene("coaster", 0, None).objects["bottle"].describe(scene.objects["table"].start_pose())
    assert (bottle.shape, bottle.size) == ("cylinder", [0.028, 0.10])


def place_height(scene) -> float:
    """Height of the bottle's centre standing on the coaster: where the hand must bring it."""
    coaster = scene.objects["coaster"]
    return coaster.pos[2] + coaster.half_extents()[2] + scene.objects["bottle"].half_extents()[2]


def reaches(arm: str, position) -> bool:
    return kinematics().solve_ik(arm, Pose(position=Vec3(*position)), orientation=False).success


def test_one_arm_coaster_is_reachable_by_the_arm_that_grasps_the_bottle():
    scene = build_scene("coaster", 0, None)
    bottle, (cx, cy, _) = scene.objects["bottle"].pos, scene.objects["coaster"].pos
    assert reaches("right", bottle) and reaches("right", (cx, cy, place_height(scene)))


def test_handover_coaster_is_reachable_only_by_the_other_arm():
    scene = build_scene("coaster_handover", 0, None)
    (cx, cy, _), place = scene.objects["coaster"].pos, place_height(scene)
    assert reaches("right", scene.objects["bottle"].pos)
    assert not reaches("right", (cx, cy, place)) and not reaches("right", (cx, cy, place + 0.1))
    assert reaches("left", (cx, cy, place))


def test_granules_touch_the_fingertips_but_not_the_arms():
    robot = load_robot()
    model = build_scene("pour", 0, robot).model
    granule = model.geom(build_scene("pour", 0, None).granules[0])
    fingers = {model.joint(j).bodyid[0] for arm in robot.arms.values() for j in arm.finger_joints}

    def touches(g: int) -> bool:
        return bool(
            model.geom_contype[g] & granule.conaffinity[0] or granule.contype[0] & model.geom_conaffinity[g]
        )

    solid = [g for g in range(model.ngeom) if model.geom_contype[g] or model.geom_conaffinity[g]]
    finger_geoms = [g for g in solid if model.geom_bodyid[g] in fingers]
    arm_geoms = [
        g for g in solid if model.body_rootid[model.geom_bodyid[g]] == model.body_rootid[min(fingers)]
    ]
    assert finger_geoms and all(touches(g) for g in finger_geoms)
    assert not any(touches(g) for g in arm_geoms if g not in finger_geoms)
    assert touches(model.geom("container_0").id) and touches(model.geom("target_0").id)
