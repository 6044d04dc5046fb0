"""DMPs: a learned primitive reproduces its demonstrations and carries their shape to a new goal."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from services.detector.dmp import Dmp, DmpParameters
from services.detector.errors import DatasetError

DT = 0.01


def _reach(duration: float, start: np.ndarray, goal: np.ndarray, lift: float = 0.1) -> np.ndarray:
    """A reach that starts and ends at rest: minimum jerk to the goal, with a lift in z in the middle."""
    s = np.linspace(0.0, 1.0, round(duration / DT) + 1)[:, None]
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    return start + (goal - start) * blend + np.sin(np.pi * s) ** 2 * np.array([0.0, 0.0, lift])


START = np.array([0.3, -0.2, 0.1])
GOAL = np.array([0.45, 0.1, 0.1])


def test_a_dmp_reproduces_its_demonstration():
    demo = _reach(2.0, START, GOAL)
    rollout = Dmp.fit([demo], DT).rollout(START, GOAL, dt=DT)
    assert rollout.y.shape == demo.shape
    assert np.abs(rollout.y - demo).max() < 0.005  # 5 mm on a 30 cm reach with a 10 cm lift
    assert rollout.t[-1] == pytest.approx(2.0)


def test_demonstrations_of_other_durations_and_amplitudes_average_into_one_shape():
    demos = [_reach(1.5, START, GOAL), _reach(2.5, START, START + 1.5 * (GOAL - START))]
    dmp = Dmp.fit(demos, DT)
    assert dmp.params.duration == pytest.approx(2.0)
    for demo in demos:
        rollout = dmp.rollout(demo[0], demo[-1], duration=(len(demo) - 1) * DT, dt=DT)
        assert np.abs(rollout.y - demo).max() < 0.01


def test_a_demonstration_nearly_flat_in_one_dimension_does_not_throw_the_others_off():
    # z: the first demo ends 0.5 mm from where it started after a 2 cm lift, the second rises 10 cm
    # along another profile. Its forcing term divided by its own tiny scale once threw rollouts ~2 m off.
    s = np.linspace(0.0, 1.0, 161)[:, None]
    rise = np.array([0.4, 0.0, 0.15]) + np.array([-0.1, 0.2, 0.1]) * (0.5 - 0.5 * np.cos(np.pi * s))
    flat = _reach(2.0, START, GOAL + np.array([0.0, 0.0, 0.0005]), lift=0.02)
    demos = [flat, rise]
    dmp = Dmp.fit(demos, DT)
    for demo in demos:
        rollout = dmp.rollout(demo[0], demo[-1], duration=(len(demo) - 1) * DT, dt=DT)
        assert np.abs(rollout.y[-1] - demo[-1]).max() < 0.003
        # the first demo's lift has no net movement to scale with: at worst the rollout goes straight
        assert np.abs(rollout.y - demo).max() < 0.025


def test_a_dmp_reaches_a_new_goal_keeping_the_demonstrated_shape():
    demo = _reach(2.0, START, GOAL)
    goal = np.array([0.35, 0.3, 0.05])
    rollout = Dmp.fit([demo], DT).rollout(START, goal, dt=DT)
    assert np.abs(rollout.y[-1] - goal).max() < 0.003
    assert np.abs(rollout.yd[-1]).max() < 0.02
    # x and y keep the minimum-jerk profile, scaled to the new distance
    progress = (rollout.y[:, :2] - START[:2]) / (goal - START)[:2]
    demo_progress = (demo[:, :2] - START[:2]) / (GOAL - START)[:2]
    assert np.abs(progress - demo_progress).max() < 0.02
    # z went nowhere in the demonstration, so its lift is not scaled away: it peaks when the demo's
    # did, well above the straight line to the new height
    assert abs(np.argmax(rollout.y[:, 2]) - np.argmax(demo[:, 2])) <= 5
    assert (rollout.y[:, 2] - np.linspace(0.1, 0.05, len(demo))).max() > 0.07


def test_a_dmp_survives_being_stored_as_data():
    dmp = Dmp.fit([_reach(2.0, START, GOAL)], DT)
    again = Dmp(msgspec.json.decode(msgspec.json.encode(dmp.params), type=DmpParameters))
    np.testing.assert_array_equal(again.rollout(START, GOAL).y, dmp.rollout(START, GOAL).y)


def test_demonstrations_of_different_dimensions_are_refused():
    with pytest.raises(DatasetError, match="different dimensions"):
        Dmp.fit([np.zeros((10, 3)), np.zeros((10, 2))], DT)


def test_a_goal_of_the_wrong_size_is_refused():
    with pytest.raises(DatasetError, match=r"shape \(3,\)"):
        Dmp.fit([_reach(1.0, START, GOAL)], DT).rollout(START, np.zeros(2))
