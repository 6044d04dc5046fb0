"""Joins: from wherever the joints are commanded onto a trajectory, never changing more than max_step_rad
in a control period, and then exactly the trajectory (as the twin interpolates it)."""

from __future__ import annotations

import numpy as np
import pytest

from common.messages import JointTrajectory, TrajectoryPoint
from common.trajectory import Segment
from services.executor.joins import Playback, join, needs_join

PERIOD_NS = 10_000_000
MAX_STEP = 0.01
NAMES = ["a", "b"]


def planned() -> JointTrajectory:
    """A rest-to-rest move of two joints over 2 s through a middle point, with velocities."""
    return JointTrajectory(
        NAMES,
        [
            TrajectoryPoint(0, [0.0, 0.0], [0.0, 0.0]),
            TrajectoryPoint(1_000_000_000, [0.5, -0.3], [0.6, -0.3]),
            TrajectoryPoint(2_000_000_000, [0.8, -0.4], [0.0, 0.0]),
        ],
    )


def sampled(segment: Segment, start_ns: int, end_ns: int) -> np.ndarray:
    return np.array([segment.at(t) for t in range(start_ns, end_ns + 1, PERIOD_NS)])


def test_a_trajectory_starting_where_the_joints_are_commanded_at_rest_needs_no_join():
    x = Segment.of(0, planned())
    assert not needs_join(np.zeros(2), x, 0)
    assert needs_join(np.array([0.0, 0.05]), x, 0)
    assert needs_join(np.zeros(2), x, 500_000_000), "played from later than its start"


def test_a_join_from_elsewhere_moves_within_max_step_per_period_and_then_is_the_trajectory():
    x = Segment.of(0, planned())
    commanded = np.array([0.3, 0.2])
    joined = join(NAMES, commanded, x, 0, 5_000_000_000, PERIOD_NS, MAX_STEP)
    sent = Segment.of(5_000_000_000, joined.trajectory)
    assert sent.at(5_000_000_000) == pytest.approx(commanded, abs=1e-12)
    path = sampled(sent, 5_000_000_000, sent.end_ns)
    assert np.abs(np.diff(path, axis=0)).max() <= MAX_STEP + 1e-12
    assert joined.largest_step_rad <= MAX_STEP
    playback = joined.playback
    ramp_end = playback.start_ns + playback.ramp_ns
    assert playback.ramp_ns >= 1.5 * 0.3 / MAX_STEP * PERIOD_NS, "a 0.3 rad residual takes 45 periods or more"
    for t in range(ramp_end, sent.end_ns, 7_000_000):
        np.testing.assert_allclose(sent.at(t), x.at(playback.tau(t)), atol=1e-9)
    assert playback.end_ns(x.end_ns) == sent.end_ns


def test_a_resume_mid_motion_sets_off_along_the_planned_path_from_rest():
    x = Segment.of(0, planned())
    tau0 = 1_000_000_000
    held = x.at(tau0)
    joined = join(NAMES, held, x, tau0, 0, PERIOD_NS, MAX_STEP)
    assert joined.playback.warped
    sent = Segment.of(0, joined.trajectory)
    assert np.abs(sent.velocity_at(0)).max() == 0, "it starts from rest"
    for t in range(0, sent.end_ns, 13_000_000):
        np.testing.assert_allclose(sent.at(t), x.at(joined.playback.tau(t)), atol=1e-6)
    first = np.abs(sent.at(PERIOD_NS) - held).max()
    assert first < np.abs(x.at(tau0 + PERIOD_NS) - held).max() / 10, "it speeds up gradually"
    np.testing.assert_allclose(sent.at(sent.end_ns), x.at(x.end_ns), atol=1e-12)


def test_playback_runs_at_rate_one_unless_warped_and_a_warped_ramp_covers_half_its_length():
    assert Playback(100, 5).tau(150) == 55
    warped = Playback(0, 0, ramp_ns=1000, warped=True)
    assert warped.tau(1000) == 500 and warped.tau(1500) == 1000
    assert warped.end_ns(2000) == 2500


def test_a_trajectory_whose_first_point_is_after_its_start_is_joined_from_the_command():
    late = JointTrajectory(
        NAMES, [TrajectoryPoint(200_000_000, [0.0, 0.0]), TrajectoryPoint(400_000_000, [0.1, 0.0])]
    )
    x = Segment.of(0, late)
    assert needs_join(np.zeros(2), x, 0)
    joined = join(NAMES, np.array([0.02, 0.0]), x, 0, 0, PERIOD_NS, MAX_STEP)
    assert joined.trajectory.points[0].t_ns == 0 and joined.trajectory.points[0].positions == [0.02, 0.0]


def test_a_segments_velocity_is_the_derivative_of_its_positions():
    x = Segment.of(0, planned())
    for t in (1, 300_000_000, 999_999_000, 1_000_001_000, 1_700_000_000):
        slope = (x.at(t + 1000) - x.at(t - 1000)) / 2e-6
        np.testing.assert_allclose(x.velocity_at(t), slope, rtol=1e-5, atol=1e-6)
    assert np.abs(x.velocity_at(2_500_000_000)).max() == 0, "it holds its last point"
