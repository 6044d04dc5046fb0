"""One arm's motions: OMPL around an obstacle, seeded repeats, Cartesian approaches, and why they fail."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from common.messages import Header, ObjectDescription, Pose, Vec3, WorldDescription
from common.robot.transforms import pose_to_arrays, quat_angle
from services.planner.errors import (
    GoalInCollisionError,
    IkFailedError,
    NoPathError,
    OutOfLimitsError,
    PathInCollisionError,
    StartInCollisionError,
)
from services.planner.motion import ArmMotion
from services.planner.scene_model import SceneModel
from services.twin.scenes.base import TABLE_TOP_Z
from tests.services.twin.scripted import SIDE_GRASP

H = Header(robot="sim", seq=0, stamp_ns=0)
APPROACH_M = 0.10
"""Pre-grasp stand-off behind the object along the hand axis (-x), as the scripted tasks use."""
GRASPS = {
    "coaster": ("bottle", 0.0),
    "coaster_handover": ("bottle", 0.0),
    "pour": ("container", 0.0),
    "plug": ("plug", 0.005),
}
"""Object grasped in each scene, and how much deeper than its centre (test_tasks.py)."""
PALM_BEHIND_SITE_M = 0.15
"""The palm sits this far behind the grasp site along the hand axis (open jaws straddle small things)."""
FAR_RIGHT = (0.30, -0.45, -0.20)
"""A right-hand goal about 0.3 m from its home position, above the table."""


def side_pose(point) -> Pose:
    return Pose(position=Vec3(*(float(v) for v in point)), orientation=SIDE_GRASP)


def position(world: WorldDescription, name: str) -> np.ndarray:
    p = next(o for o in world.objects if o.name == name).pose.position
    return np.array([p.x, p.y, p.z])


def ik(motion: ArmMotion, point) -> np.ndarray:
    result = motion.scene.kin.solve_ik(motion.arm, side_pose(point))
    assert result.success, result
    return np.array(result.q)


@pytest.fixture
def coaster(scene_start) -> WorldDescription:
    return scene_start("coaster").world(H)


@pytest.fixture
def blocked(coaster, kinematics) -> tuple[ArmMotion, np.ndarray, np.ndarray]:
    """The right arm from home to a hand pose out on its right, a block across the straight joint path.

    The world is the coaster scene's table and that block (its bottle stands near the straight path too).
    """
    table = [o for o in coaster.objects if o.name == "table"]
    free = ArmMotion(SceneModel(kinematics, msgspec.structs.replace(coaster, objects=table)), "right")
    home = free.scene.q_full()
    goal = ik(free, FAR_RIGHT)
    middle = kinematics.fk("right", (free.arm_q(home) + goal) / 2).position
    wall = ObjectDescription("wall", "box", [0.04, 0.04, 0.04], Pose(position=middle))
    world = msgspec.structs.replace(coaster, objects=[*table, wall])
    return ArmMotion(SceneModel(kinematics, world), "right"), home, goal


def test_the_straight_joint_path_hits_the_wall_and_rrtconnect_goes_around(blocked):
    motion, home, goal = blocked
    with pytest.raises(PathInCollisionError, match="wall"):
        motion.check_path(home, np.array([motion.arm_q(home), goal]))
    path = motion.plan(home, goal, budget_s=2.0)
    assert len(path.waypoints) > 2
    np.testing.assert_allclose(path.start, motion.arm_q(home))
    np.testing.assert_allclose(path.goal, goal)
    motion.check_path(home, path.waypoints)
    lo, hi = motion.limits.T
    assert np.all(path.waypoints >= lo) and np.all(path.waypoints <= hi)
    assert path.checks > 0 and path.planning_s > 0


def test_plans_with_the_same_seed_repeat_and_other_seeds_differ(blocked):
    motion, home, goal = blocked
    first, again = motion.plan(home, goal), motion.plan(home, goal)
    np.testing.assert_array_equal(first.waypoints, again.waypoints)
    motion.seed = 7
    other = motion.plan(home, goal)
    assert other.waypoints.shape != first.waypoints.shape or not np.allclose(other.waypoints, first.waypoints)


@pytest.mark.parametrize("scene", list(GRASPS))
def test_an_approach_to_each_scenes_grasp_is_ik_valid_and_touches_only_the_grasped_object(
    scene, scene_start, kinematics
):
    world = scene_start(scene).world(H)
    obj, depth = GRASPS[scene]
    motion = ArmMotion(SceneModel(kinematics, world), "right")
    home = motion.scene.q_full()
    grasp = position(world, obj) + np.array([depth, 0.0, 0.0])
    transit = motion.plan(home, ik(motion, grasp - [APPROACH_M, 0.0, 0.0]))
    pre = motion.full(home, transit.goal)
    motion.scene.allow(obj, "right")
    approach = motion.line(pre, side_pose(grasp))
    np.testing.assert_allclose(approach.start, transit.goal)
    assert len(approach.waypoints) >= APPROACH_M / 0.01
    motion.check_path(home, approach.waypoints)
    for q in approach.waypoints:
        position_m, quat = pose_to_arrays(kinematics.fk("right", q))
        offset = position_m - grasp
        assert abs(offset[1]) < 1e-3 and abs(offset[2]) < 1e-3, "on the straight line in"
        assert quat_angle(quat, pose_to_arrays(side_pose(grasp))[1]) < 1e-2
    motion.scene.forbid(obj, "right")
    reached = motion.full(home, approach.goal)
    assert not motion.scene.collisions(reached) or all(
        obj in (c.a, c.b) for c in motion.scene.collisions(reached)
    ), motion.scene.describe(reached)


def test_a_start_in_collision_names_the_pair(blocked):
    motion, home, goal = blocked
    low = motion.scene.kin.solve_ik("right", side_pose([0.35, -0.35, TABLE_TOP_Z + 0.01]), orientation=False)
    with pytest.raises(StartInCollisionError, match="table") as caught:
        motion.plan(motion.full(home, low.q), goal)
    assert any("table" in (c.a, c.b) for c in caught.value.contacts)


def test_a_goal_in_collision_or_outside_the_limits_is_refused_before_searching(blocked):
    motion, home, _ = blocked
    palm_in_wall = position_of_wall(motion) + np.array([PALM_BEHIND_SITE_M, 0.0, 0.0])
    inside = motion.scene.kin.solve_ik("right", side_pose(palm_in_wall))
    assert inside.success, inside
    with pytest.raises(GoalInCollisionError, match="wall"):
        motion.plan(home, inside.q)
    beyond = motion.limits[:, 1] + [0.5, 0, 0, 0, 0, 0, 0]
    with pytest.raises(OutOfLimitsError, match=r"openarm_right_joint1 .* not in"):
        motion.plan(home, beyond)
    with pytest.raises(OutOfLimitsError, match="7 finite joint values"):
        motion.plan(home, [0.0, 0.0])


def test_no_path_within_the_budget_says_so(blocked):
    motion, home, goal = blocked
    with pytest.raises(NoPathError, match=r"no collision-free path within 0\.00 s"):
        motion.plan(home, goal, budget_s=0.0)


def test_a_cartesian_line_out_of_reach_names_the_waypoint_ik_missed(coaster, kinematics):
    motion = ArmMotion(SceneModel(kinematics, coaster), "right")
    home = motion.scene.q_full()
    with pytest.raises(IkFailedError, match=r"no IK for waypoint \d+ at \(0\.\d+, .*misses by") as caught:
        motion.line(home, side_pose([0.9, -0.2, -0.1]))
    assert caught.value.index > 10, "the line starts within reach"


def test_a_cartesian_line_into_the_table_names_the_pair_and_waypoint(coaster, kinematics):
    motion = ArmMotion(SceneModel(kinematics, coaster), "right")
    home = motion.scene.q_full()
    start = motion.full(home, ik(motion, [0.30, -0.38, -0.22]))
    with pytest.raises(PathInCollisionError, match="table") as caught:
        motion.line(start, side_pose([0.30, -0.38, TABLE_TOP_Z + 0.005]))
    assert caught.value.index >= 1
    assert any("table" in (c.a, c.b) for c in caught.value.contacts)


def position_of_wall(motion: ArmMotion) -> np.ndarray:
    placement = motion.scene.geometry.geometryObjects[motion.scene._objects["wall"][0]].placement
    return placement.translation.copy()
