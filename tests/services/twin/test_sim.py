"""The Sim: commands followed or refused (the robot then holds), reset, observation, world description."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from common.errors import ConfigError
from common.messages import GripperTarget, JointTrajectory, JointTrajectorySegment, SetEStop, TrajectoryPoint
from services.twin.errors import CommandError, HeldError
from services.twin.facts import ContactFacts
from services.twin.noise import Noise
from services.twin.sim import Sim
from tests.services.twin.scripted import H, arm_q, steps

RIGHT = [f"openarm_right_joint{i}" for i in range(1, 8)]
S = 1_000_000_000
DELTA = np.array([0.2, 0.1, 0.1, -0.3, 0.2, 0.1, -0.2])
"""A move from home that stays inside every right-arm joint's limits."""


def trajectory(names, *points) -> JointTrajectory:
    return JointTrajectory(joint_names=list(names), points=[TrajectoryPoint(t, list(q)) for t, q in points])


def home(sim: Sim) -> np.ndarray:
    return np.array([sim.robot.home_q[j] for j in RIGHT])


def assert_holds(sim: Sim, before: np.ndarray) -> None:
    steps(sim, 0.3)
    assert np.abs(arm_q(sim) - before).max() < 2e-3


def test_a_valid_segment_is_tracked(coaster_sim):
    sim = coaster_sim
    goal = home(sim) + DELTA
    sim.command_trajectory(sim.time_ns, trajectory(RIGHT, (0, home(sim)), (S, goal)))
    steps(sim, 0.5)
    assert np.abs(arm_q(sim) - goal).max() > 0.02, "still under way at half time"
    steps(sim, 1.0)
    assert np.abs(arm_q(sim) - goal).max() < 0.01


def test_a_cubic_segment_with_velocities_is_tracked(coaster_sim):
    sim = coaster_sim
    mid, goal = home(sim) + 0.5 * DELTA, home(sim) + DELTA
    points = [TrajectoryPoint(0, list(home(sim)), [0.0] * 7), TrajectoryPoint(S // 2, list(mid), [0.2] * 7)]
    points.append(TrajectoryPoint(S, list(goal), [0.0] * 7))
    sim.command_trajectory(sim.time_ns, JointTrajectory(joint_names=RIGHT, points=points))
    steps(sim, 1.5)
    assert np.abs(arm_q(sim) - goal).max() < 0.01


def test_a_first_point_later_than_zero_is_reached_from_the_current_command(coaster_sim):
    sim = coaster_sim
    goal = home(sim) + DELTA
    sim.command_trajectory(sim.time_ns + S // 10, trajectory(RIGHT, (S, goal)))
    steps(sim, 0.6)
    assert 0.05 < np.abs(arm_q(sim) - home(sim)).max() < 0.25, "a ramp, not a jump"
    steps(sim, 1.0)
    assert np.abs(arm_q(sim) - goal).max() < 0.01


def bad_monotonic() -> JointTrajectory:
    traj = trajectory(RIGHT[:1], (0, [0.0]), (S, [0.1]))
    msgspec.structs.force_setattr(traj, "points", list(reversed(traj.points)))
    return traj


REFUSED = [
    (lambda: trajectory(["openarm_right_joint9"], (0, [0.0])), "unknown joints .*openarm_right_joint9"),
    (lambda: trajectory(["openarm_right_finger_joint1"], (0, [0.0])), "unknown joints"),
    (lambda: trajectory(RIGHT[:1], (0, [float("nan")])), "non-finite position nan for openarm_right_joint1"),
    (
        lambda: trajectory(RIGHT[3:4], (0, [0.3]), (S, [3.0])),
        r"openarm_right_joint4 target 3.0000 rad at point 1",
    ),
    (lambda: trajectory(RIGHT[:1]), "no points"),
    (lambda: trajectory(RIGHT[:1] * 2, (0, [0.0, 0.0])), "named twice"),
    (bad_monotonic, "increasing"),
    (
        lambda: trajectory(RIGHT[3:4], (0, [2.0]), (S // 10, [0.5])),
        r"openarm_right_joint4 would move at 15.000 rad/s between points 0 and 1, over its velocity limit",
    ),
    (
        lambda: JointTrajectory(
            RIGHT[2:3], [TrajectoryPoint(0, [0.0], [0.0]), TrajectoryPoint(S, [0.1], [-6])]
        ),
        r"openarm_right_joint3 would move at 6.000 rad/s at point 1, over its velocity limit 5.445",
    ),
    (
        lambda: trajectory(RIGHT[3:4], (S // 100, [1.35])),
        r"openarm_right_joint4 would move at 100.000 rad/s between points 0 and 1",
    ),
]


@pytest.mark.parametrize(("make", "reason"), REFUSED)
def test_bad_trajectories_are_refused_and_the_robot_keeps_holding(coaster_sim, make, reason):
    sim = coaster_sim
    before = arm_q(sim)
    with pytest.raises(CommandError, match=reason):
        sim.command_trajectory(sim.time_ns, make())
    assert_holds(sim, before)


def test_a_segment_at_its_joints_top_speed_is_followed(coaster_sim):
    """5.0 rad/s on joint 4, whose limit (the vendor's) is 5.445 rad/s; the servo lags, the twin accepts."""
    sim = coaster_sim
    start = home(sim)[3]
    sim.command_trajectory(sim.time_ns, trajectory(RIGHT[3:4], (0, [start]), (S // 10, [start - 0.5])))
    steps(sim, 1.0)
    assert abs(arm_q(sim)[3] - (start - 0.5)) < 0.01


def test_a_refused_splice_leaves_the_running_segment_alone(coaster_sim):
    sim = coaster_sim
    goal = home(sim) + DELTA
    sim.command_trajectory(sim.time_ns, trajectory(RIGHT, (0, home(sim)), (S, goal)))
    with pytest.raises(CommandError):
        sim.command_trajectory(sim.time_ns, trajectory(RIGHT[:1], (0, [99.0])))
    steps(sim, 1.5)
    assert np.abs(arm_q(sim) - goal).max() < 0.01


@pytest.mark.parametrize(
    ("target", "reason"),
    [
        (GripperTarget("middle", 0.5), "unknown gripper 'middle'; grippers: left, right"),
        (GripperTarget("left", 1.5), r"opening 1.5 is outside \[0, 1\]"),
        (GripperTarget("left", float("inf")), "opening inf"),
    ],
)
def test_bad_gripper_commands_are_refused(coaster_sim, target, reason):
    sim = coaster_sim
    before = arm_q(sim)
    with pytest.raises(CommandError, match=reason):
        sim.command_gripper(sim.time_ns, target)
    assert_holds(sim, before)


def test_a_negative_start_time_is_refused(coaster_sim):
    with pytest.raises(CommandError, match="start_ns"):
        coaster_sim.command_gripper(-1, GripperTarget("left", 0.0))


def test_hold_stops_a_motion_where_it_is(coaster_sim):
    sim = coaster_sim
    sim.command_trajectory(sim.time_ns, trajectory(RIGHT, (0, home(sim)), (S, home(sim) + DELTA)))
    steps(sim, 0.5)
    sim.hold()
    assert_holds(sim, arm_q(sim))


def test_the_estop_holds_the_arms_and_follows_no_command_until_released_and_re_armed(coaster_sim):
    sim = coaster_sim
    sim.command_trajectory(sim.time_ns, trajectory(RIGHT, (0, home(sim)), (S, home(sim) + DELTA)))
    steps(sim, 0.3)
    sim.inject(SetEStop(pressed=True))
    pressed_at = arm_q(sim)
    move = trajectory(RIGHT, (0, pressed_at), (S, home(sim)))
    with pytest.raises(HeldError, match="e-stop is pressed"):
        sim.command_trajectory(sim.time_ns, move)
    with pytest.raises(HeldError, match="e-stop is pressed"):
        sim.command_gripper(sim.time_ns, GripperTarget("left", 0.0), rearm=1)
    assert_holds(sim, pressed_at)
    shown = sim.observe(H)
    assert shown.estop and not shown.armed and shown.estop_releases == 0

    sim.inject(SetEStop(pressed=False))
    shown = sim.observe(H)
    assert not shown.estop and not shown.armed and shown.estop_releases == 1
    for rearm, named in ((0, "names none"), (2, "names release 2")):
        with pytest.raises(HeldError, match=f"until one re-arms it naming that release; it {named}"):
            sim.command_trajectory(sim.time_ns, move, rearm=rearm)
    assert_holds(sim, pressed_at)
    with pytest.raises(CommandError, match="unknown gripper"):
        sim.command_gripper(sim.time_ns, GripperTarget("middle", 0.0), rearm=1)
    assert not sim.armed, "a command the twin refuses re-arms nothing"
    sim.command_trajectory(sim.time_ns, move, rearm=1)
    assert sim.observe(H).armed
    steps(sim, 1.2)
    assert np.abs(arm_q(sim) - home(sim)).max() < 2e-3, "it moves again once re-armed"


def test_follow_says_which_commands_were_not_followed_and_why(coaster_sim):
    sim = coaster_sim
    header = H
    bad = JointTrajectorySegment(header, "jc-bad", sim.time_ns, trajectory(["elbow"], (0, [0.0])))
    assert sim.follow(bad)[0] == "refused" and "unknown joints ['elbow']" in sim.follow(bad)[1]
    sim.inject(SetEStop(pressed=True))
    hold = trajectory(RIGHT, (0, home(sim)))
    good = JointTrajectorySegment(header, "jc-good", sim.time_ns, hold, lease_ns=50_000_000)
    assert sim.follow(good)[0] == "held"
    sim.inject(SetEStop(pressed=False))
    assert sim.follow(good)[0] == "held"
    assert sim.follow(msgspec.structs.replace(good, rearm=1)) is None


def test_a_second_press_and_release_needs_the_second_release_named(coaster_sim):
    sim = coaster_sim
    move = trajectory(RIGHT, (0, home(sim)))
    for release in (1, 2):
        sim.inject(SetEStop(pressed=True))
        sim.inject(SetEStop(pressed=False))
        if release == 2:
            with pytest.raises(HeldError, match="release 2"):
                sim.command_trajectory(sim.time_ns, move, rearm=1)
        sim.command_trajectory(sim.time_ns, move, rearm=release)
    sim.reset()
    assert (sim.estop_releases, sim.armed) == (0, True), "a new episode starts armed"


def test_reset_restarts_the_same_world_and_counts_episodes(coaster_sim):
    sim = coaster_sim
    start, episode = sim.data.qpos.copy(), sim.episode
    sim.command_trajectory(0, trajectory(RIGHT, (0, home(sim)), (S, home(sim) + DELTA)))
    steps(sim, 0.5)
    sim.reset()
    assert (sim.time_ns, sim.episode) == (0, episode + 1)
    assert np.array_equal(sim.data.qpos, start)
    steps(sim, 0.5)
    assert np.abs(arm_q(sim) - home(sim)).max() < 2e-3, "the old command is gone"


def test_reset_to_another_scene_and_an_unknown_one(coaster_sim):
    sim = coaster_sim
    sim.reset("coaster_handover", 4)
    assert (sim.scene_name, sim.seed) == ("coaster_handover", 4)
    assert sim.true_pose("coaster")[0][1] > 0.3
    with pytest.raises(ConfigError, match="unknown scene"):
        sim.reset("nowhere")
    sim.reset("coaster", 0)


def test_observation_lists_joints_objects_hands_and_tracking(coaster_sim):
    obs = coaster_sim.observe(H)
    assert len(obs.joints.names) == 18 and obs.joints.names[0] == "openarm_left_joint1"
    assert len(obs.joints.positions) == len(obs.joints.velocities) == len(obs.joints.efforts) == 18
    assert set(obs.objects) == {"bottle", "coaster"}
    assert set(obs.end_effectors) == set(obs.tracking_error) == {"left", "right"}
    assert max(obs.tracking_error.values()) < 1e-3


def test_tracking_error_is_the_hand_lag_behind_the_command(coaster_sim):
    sim = coaster_sim
    sim.command_trajectory(sim.time_ns, trajectory(RIGHT, (0, home(sim)), (S // 5, home(sim) + DELTA)))
    steps(sim, 0.1)
    lag = sim.observe(H).tracking_error
    assert lag["right"] > 0.005 > lag["left"]


def test_noise_is_seeded_so_runs_repeat():
    noisy = [Sim("plug", 5, noise=Noise(0.01, 0.01, 0.01)) for _ in range(2)]
    a, b = (s.observe(H) for s in noisy)
    assert a == b
    truth = noisy[0].true_pose("plug")[0]
    assert np.linalg.norm(truth - np.array(msgspec.structs.astuple(a.objects["plug"].position))) > 1e-4


def test_world_description_lists_every_object_with_shape_and_pose(coaster_sim):
    world = coaster_sim.world(H)
    assert (world.scene, world.seed, world.robot) == ("coaster", 0, "openarm")
    by_name = {o.name: o for o in world.objects}
    assert set(by_name) == {"table", "bottle", "coaster"}
    assert by_name["table"].surface and not by_name["table"].movable
    assert by_name["coaster"].surface and by_name["coaster"].movable
    bottle = by_name["bottle"]
    assert bottle.shape == "cylinder"
    assert bottle.pose.position.z == pytest.approx(-0.235, abs=1e-3)


@pytest.mark.physics
@pytest.mark.parametrize("scene", ["pour", "coaster", "plug"])
def test_the_robot_at_home_touches_nothing_and_objects_stay(sims, scene):
    sim = sims.get(scene) or sims.setdefault(scene, Sim(scene, 0, noise=Noise.off()))
    sim.reset(seed=0)
    start = {name: sim.true_pose(name)[0] for name in sim.scene.movable}
    steps(sim, 0.5)
    labels = ContactFacts(sim.scene)
    assert not labels.touched(labels.contacts(sim.data))
    for name, position in start.items():
        assert np.linalg.norm(sim.true_pose(name)[0] - position) < 1e-3, name
