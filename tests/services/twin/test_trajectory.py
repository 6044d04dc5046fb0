"""Joint timelines: interpolation inside a segment, holding at its ends, replacement from a start."""

from __future__ import annotations

import numpy as np
import pytest

from common.trajectory import Segment, Tracker

MS = 1_000_000


def linear(start_ns: int, times_ms: list[int], positions: list[list[float]]) -> Segment:
    return Segment(start_ns, np.array(times_ms, dtype=float) * MS, np.array(positions, dtype=float))


def test_linear_segment_interpolates_and_holds_its_ends():
    seg = linear(100 * MS, [0, 1000], [[0.0, 1.0], [1.0, -1.0]])
    assert seg.at(0) == pytest.approx([0.0, 1.0])
    assert seg.at(600 * MS) == pytest.approx([0.5, 0.0])
    assert seg.at(5000 * MS) == pytest.approx([1.0, -1.0])
    assert seg.end_ns == 1100 * MS


def test_cubic_segment_meets_its_points_and_velocities():
    seg = Segment(0, np.array([0.0, 1e9]), np.array([[0.0], [1.0]]), np.array([[0.0], [0.0]]))
    assert seg.at(int(0.5e9)) == pytest.approx([0.5])
    early = seg.at(int(0.01e9))[0]
    assert 0 < early < 0.01 * 0.5, "zero start velocity: the curve leaves slower than the straight line"


def test_new_segment_replaces_the_old_one_from_its_start_only():
    tracker = Tracker(["a", "b"], [0.0, 0.0])
    tracker.command(["a", "b"], linear(0, [0, 1000], [[0.0, 0.0], [1.0, 1.0]]))
    tracker.command(["a"], linear(500 * MS, [0, 500], [[-1.0], [-1.0]]))
    assert tracker.at(250 * MS) == pytest.approx([0.25, 0.25])
    assert tracker.at(750 * MS) == pytest.approx([-1.0, 0.75])
    assert tracker.at(2000 * MS) == pytest.approx([-1.0, 1.0])


def test_values_at_a_future_instant_do_not_prune_the_timeline():
    tracker = Tracker(["a"], [0.0])
    tracker.command(["a"], linear(1000 * MS, [0, 1000], [[2.0], [4.0]]))
    assert tracker.values_at(["a"], 1500 * MS) == pytest.approx([3.0])
    assert tracker.at(10 * MS) == pytest.approx([0.0]), "before the segment starts the hold still applies"


def test_hold_drops_everything_planned():
    tracker = Tracker(["a"], [0.0])
    tracker.command(["a"], linear(1000 * MS, [0, 10], [[2.0], [2.0]]))
    tracker.hold([0.3], 500 * MS)
    assert tracker.at(5000 * MS) == pytest.approx([0.3])
