"""Segmentation by sliding-window voting: the vote, the short-run merge, and a trained Action Model
recovering a synthetic demonstration's action sequence and boundaries."""

from __future__ import annotations

import numpy as np
import pytest

from services.detector.config import SupervisedConfig
from services.detector.errors import DatasetError
from services.detector.models import ActionModel
from services.detector.segmentation import Segment, runs, segment, vote
from services.detector.training import train_supervised
from tests.services.detector.conftest import WINDOW
from tests.services.detector.synthetic import FEATURES, LABELS, labelled_windows, sequence


def test_each_sample_takes_the_label_most_windows_covering_it_voted():
    # windows of 4 every 2 samples over 8 samples; the two windows over samples 4..7 say 1
    starts = np.array([-2, 0, 2, 4, 6])
    labels = np.array([0, 0, 0, 1, 1])
    assert vote(starts, labels, 4, 8, 2).tolist() == [0, 0, 0, 0, 0, 0, 1, 1]


def test_a_sample_no_window_covers_is_an_error():
    with pytest.raises(DatasetError, match="covered by no window"):
        vote(np.array([0]), np.array([0]), 2, 4, 2)


def test_short_runs_are_split_between_their_neighbours():
    labels = np.array([0] * 10 + [2] * 2 + [1] * 10 + [2] * 3)
    assert runs(labels, 4) == [Segment(0, 0, 11), Segment(1, 11, 25)]


def test_a_trained_action_model_recovers_the_sequence_and_its_boundaries(action_config):
    rng = np.random.default_rng(3)
    x, y = labelled_windows(384, WINDOW, rng)
    model = train_supervised(
        action_config,
        x,
        y,
        SupervisedConfig(steps=100, batch_size=32, lr=3e-3),
        features=FEATURES,
        labels=LABELS,
    ).model
    trajectory, truth = sequence([2, 0, 1, 2], [120, 90, 150, 100], rng)
    result = segment(model, trajectory, stride=4, min_length=20)
    assert result.sequence == [2, 0, 1, 2]
    starts = [s.start for s in result.segments]
    assert np.abs(np.array(starts) - [0, 120, 210, 360]).max() <= WINDOW // 4  # a quarter window
    assert (result.per_sample == truth).mean() > 0.95


def test_a_trajectory_with_other_features_is_refused(action_config):
    with pytest.raises(DatasetError, match=r"shape \(T, 4\)"):
        segment(ActionModel(action_config), np.zeros((100, 5)))
