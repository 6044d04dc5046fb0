"""The array interface: windows that end at the sample they judge, their phases, and refused arrays."""

from __future__ import annotations

import numpy as np
import pytest

from services.detector.errors import DatasetError
from services.detector.windows import (
    END,
    batch_index,
    check_labels,
    check_windows,
    phase_of,
    phase_windows,
    sliding_windows,
)


def test_windows_end_every_stride_and_at_the_last_sample():
    trajectory = np.arange(10, dtype=np.float32)[:, None]
    x, ends = sliding_windows(trajectory, window=4, stride=3)
    assert ends.tolist() == [0, 3, 6, 9]
    assert x[:, -1, 0].tolist() == [0, 3, 6, 9]
    assert x[-1, :, 0].tolist() == [6, 7, 8, 9]


def test_a_window_before_the_start_repeats_the_first_sample():
    x, _ = sliding_windows(np.array([[5.0], [6.0]]), window=4, stride=1)
    assert x[:, :, 0].tolist() == [[5, 5, 5, 5], [5, 5, 5, 6]]


def test_phases_are_the_thirds_of_the_action_the_window_ends_in():
    assert phase_of(np.arange(9), 9).tolist() == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    x, phase = phase_windows(np.zeros((30, 2)), window=5, stride=10)
    assert x.shape == (3, 5, 2)
    assert phase.tolist() == [0, 1, END]


def test_windows_of_the_wrong_shape_or_with_nan_are_refused_naming_where():
    with pytest.raises(DatasetError, match=r"shape \(N, T, F\); got shape \(4, 3\)"):
        check_windows(np.zeros((4, 3)))
    bad = np.zeros((2, 3, 4), np.float32)
    bad[1, 2, 3] = np.nan
    with pytest.raises(DatasetError, match="window 1, sample 2, feature 3"):
        check_windows(bad)
    with pytest.raises(DatasetError, match="F = 4 features; the model takes 5"):
        check_windows(np.zeros((2, 3, 4)), n_features=5)


def test_labels_out_of_range_or_of_the_wrong_count_are_refused():
    with pytest.raises(DatasetError, match=r"action must lie in \[0, 3\)"):
        check_labels(np.array([0, 3]), 2, 3, "action")
    with pytest.raises(DatasetError, match=r"shape \(3,\), one per window"):
        check_labels(np.array([0, 1]), 3, 3)
    with pytest.raises(DatasetError, match="must be integers"):
        check_labels(np.array([0.0, 1.0]), 2, 3)


def test_a_balanced_batch_draws_as_many_of_each_class_however_rare():
    y = np.array([0] * 95 + [1] * 4 + [2])
    rng = np.random.default_rng(0)
    index = batch_index(rng, y, 30, balanced=True)
    assert np.bincount(y[index]).tolist() == [10, 10, 10]
    assert y[index[:10]].tolist() == [2] * 10  # classes in descending order: a binary task's 1s first
    assert len(batch_index(rng, y, 2, balanced=True)) == 3  # at least one of each class
    plain = batch_index(rng, y, 30)
    assert len(set(plain.tolist())) == 30 and np.bincount(y[plain])[0] > 20
    with pytest.raises(DatasetError, match="no labelled windows"):
        batch_index(rng, y[:0], 4, balanced=True)
