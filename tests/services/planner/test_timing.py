"""Time parameterisation: limits hold on the curve the twin follows, and planned paths stay collision-free."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from common.codec import decode
from common.messages import Header, JointTrajectory, Pose, Vec3
from common.trajectory import Segment
from services.planner.errors import TimingError
from services.planner.motion import ArmMotion
from services.planner.scene_model import SceneModel
from services.planner.timing import DEFAULT_LIMITS, Limits, check_trajectory, hermite, time_parameterise
from tests.services.twin.scripted import SIDE_GRASP

H = Header(robot="sim", seq=0, stamp_ns=0)
NAMES = [f"j{i}" for i in range(7)]
FD_TOLERANCE = 1.03
"""Finite differences at 1 ms of the followed curve may exceed the exact peak by this much."""


def finite_difference_peaks(trajectory: JointTrajectory, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """Peak |velocity| and |acceleration| per joint, by differencing positions the twin would command."""
    times = np.array([p.t_ns for p in trajectory.points])
    segment = Segment(
        0,
        times,
        np.array([p.positions for p in trajectory.points]),
        np.array([p.velocities for p in trajectory.points]),
    )
    stamps = np.arange(0, times[-1], dt * 1e9).astype(np.int64)
    q = np.array([segment.at(int(t)) for t in stamps])
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    return np.abs(v).max(axis=0), np.abs(a).max(axis=0)


def assert_within(trajectory: JointTrajectory, limits: Limits) -> None:
    report = check_trajectory(trajectory, limits)
    assert report.velocity_ratio <= 1.0 and report.acceleration_ratio <= 1.0, report
    peak_v, peak_a = finite_difference_peaks(trajectory)
    assert np.all(peak_v <= FD_TOLERANCE * np.asarray(limits.velocity)), peak_v
    assert np.all(peak_a <= FD_TOLERANCE * np.asarray(limits.acceleration)), peak_a


def test_a_path_with_reversals_is_timed_within_the_limits_at_rest_at_both_ends():
    rng = np.random.default_rng(3)
    path = np.cumsum(rng.uniform(-0.3, 0.3, (12, 7)), axis=0)
    trajectory = time_parameterise(NAMES, path)
    assert_within(trajectory, DEFAULT_LIMITS)
    first, last = trajectory.points[0], trajectory.points[-1]
    assert first.t_ns == 0 and first.velocities == [0.0] * 7 and last.velocities == [0.0] * 7
    np.testing.assert_allclose([p.positions for p in trajectory.points], path)
    assert decode(msgspec.msgpack.encode(trajectory), JointTrajectory) == trajectory


def test_a_dense_smooth_path_does_not_stop_at_every_point():
    s = np.linspace(0.0, 1.0, 60)[:, None]
    path = np.hstack([np.sin(2 * s + k) for k in range(7)]) * 0.5
    trajectory = time_parameterise(NAMES, path)
    assert_within(trajectory, DEFAULT_LIMITS)
    inner = np.array([p.velocities for p in trajectory.points[1:-1]])
    assert np.all(np.abs(inner).max(axis=1) > 0.01), "it moves through every inner point"


@pytest.mark.parametrize("points", [2, 11, 41])
def test_a_straight_line_takes_about_the_fastest_rest_to_rest_time_however_finely_it_is_sampled(points):
    distance = 0.2
    path = np.linspace(np.zeros(7), np.full(7, distance), points)
    trajectory = time_parameterise(NAMES, path)
    assert_within(trajectory, DEFAULT_LIMITS)
    v, a = min(DEFAULT_LIMITS.velocity), min(DEFAULT_LIMITS.acceleration)
    fastest = 2 * np.sqrt(distance / a) if distance < v * v / a else distance / v + v / a
    assert trajectory.points[-1].t_ns * 1e-9 <= 1.05 * fastest


def test_tighter_limits_give_a_slower_trajectory_within_them():
    path = np.array([[0.0] * 7, [0.5] * 7, [1.0, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]])
    fast = time_parameterise(NAMES, path)
    slow_limits = Limits.uniform(7, 0.2, 0.5)
    slow = time_parameterise(NAMES, path, slow_limits)
    assert slow.points[-1].t_ns > 2 * fast.points[-1].t_ns
    assert_within(slow, slow_limits)


def test_repeated_points_are_dropped_and_a_single_point_is_a_hold():
    path = np.array([[0.0] * 7, [0.0] * 7, [0.1] * 7, [0.1] * 7])
    positions = np.array([p.positions for p in time_parameterise(NAMES, path).points])
    np.testing.assert_allclose(positions[[0, -1]], path[[0, -1]])
    assert np.all(np.abs(np.diff(positions, axis=0)).max(axis=1) > 0), "no point repeats"
    hold = time_parameterise(NAMES, np.zeros((3, 7)))
    assert [p.t_ns for p in hold.points] == [0]


def test_bad_paths_and_limits_are_timing_errors():
    with pytest.raises(TimingError, match=r"shape \(3, 6\) does not fit 7 joint names"):
        time_parameterise(NAMES, np.zeros((3, 6)))
    with pytest.raises(TimingError, match="non-finite"):
        time_parameterise(NAMES, np.array([[0.0] * 7, [np.nan] * 7]))
    with pytest.raises(TimingError, match="positive"):
        Limits.uniform(7, 0.0, 1.0)


def test_planned_paths_are_timed_collision_free_within_limits_and_the_follower_agrees(
    scene_start, kinematics
):
    world = scene_start("coaster").world(H)
    motion = ArmMotion(SceneModel(kinematics, world), "right")
    home = motion.scene.q_full()
    bottle = next(o for o in world.objects if o.name == "bottle").pose.position
    grasp = np.array([bottle.x, bottle.y, bottle.z])
    pre = kinematics.solve_ik("right", side(grasp - [0.10, 0.0, 0.0]))
    transit = motion.plan(home, pre.q)
    motion.scene.allow("bottle", "right")
    approach = motion.line(motion.full(home, transit.goal), side(grasp))
    for path in (transit, approach):
        trajectory = time_parameterise(path.joint_names, path.waypoints)
        assert trajectory.joint_names == list(path.joint_names)
        report = check_trajectory(trajectory, DEFAULT_LIMITS, motion.scene, home)
        assert report.ok, report
        assert report.samples > len(trajectory.points)
        assert_within(trajectory, DEFAULT_LIMITS)
        times = np.linspace(0.0, report.duration_s, 7)
        followed = Segment(
            0,
            np.array([p.t_ns for p in trajectory.points]),
            np.array([p.positions for p in trajectory.points]),
            np.array([p.velocities for p in trajectory.points]),
        )
        np.testing.assert_allclose(
            hermite(trajectory, times), [followed.at(int(t * 1e9)) for t in times], atol=1e-6
        )


def test_the_checker_finds_a_collision_on_the_timed_curve(scene_start, kinematics):
    world = scene_start("coaster").world(H)
    motion = ArmMotion(SceneModel(kinematics, world), "right")
    home = motion.scene.q_full()
    bottle = next(o for o in world.objects if o.name == "bottle").pose.position
    through = kinematics.solve_ik("right", side([bottle.x + 0.05, bottle.y, bottle.z]))
    trajectory = time_parameterise(motion.joint_names, np.array([motion.arm_q(home), through.q]))
    report = check_trajectory(trajectory, DEFAULT_LIMITS, motion.scene, home)
    assert not report.ok and report.collision is not None
    assert "bottle" in (report.collision.a, report.collision.b)


def side(point) -> Pose:
    return Pose(position=Vec3(*(float(v) for v in point)), orientation=SIDE_GRASP)
