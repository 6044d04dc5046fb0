"""The eval metrics on cases worked out by hand: failure is the positive class, AUROC by ranks."""

from __future__ import annotations

import numpy as np
import pytest

from services.detector.errors import DatasetError
from services.detector.metrics import auroc, binary_metrics

FAILED = np.array([True, True, False, False, False])


def test_counts_give_precision_recall_and_f1_with_failure_positive():
    # flagged: the first failure and one success -> tp 1, fp 1, fn 1, tn 2
    m = binary_metrics(FAILED, np.array([0.9, 0.2, 0.7, 0.1, 0.0]))
    assert m["precision"] == m["recall"] == m["f1"] == 0.5
    assert m["accuracy"] == pytest.approx(3 / 5)
    assert m["f1_success"] == pytest.approx(2 / 3)  # successes: tp 2, fp 1, fn 1
    assert (m["n"], m["failures"]) == (5, 2)


def test_a_perfect_detector_scores_one_and_a_silent_one_zero_recall():
    perfect = binary_metrics(FAILED, FAILED.astype(float))
    assert perfect["f1"] == perfect["f1_success"] == perfect["auroc"] == perfect["accuracy"] == 1.0
    silent = binary_metrics(FAILED, np.zeros(5))
    assert silent["precision"] is None and silent["recall"] == 0.0 and silent["f1"] == 0.0


def test_without_failures_the_failure_metrics_are_undefined_not_made_up():
    m = binary_metrics(np.zeros(3, dtype=bool), np.zeros(3))
    assert m["f1"] is None and m["recall"] is None and m["auroc"] is None
    assert m["f1_success"] == 1.0


def test_auroc_counts_pairs_ranked_right_and_ties_half():
    assert auroc(FAILED, np.array([0.9, 0.8, 0.1, 0.2, 0.3])) == 1.0
    assert auroc(FAILED, np.array([0.1, 0.2, 0.9, 0.8, 0.7])) == 0.0
    # failure 0.5 beats 0.1 and 0.2, ties 0.5 (half); failure 0.15 beats 0.1 only: (2.5 + 1) / 6
    assert auroc(FAILED, np.array([0.5, 0.15, 0.1, 0.2, 0.5])) == pytest.approx(3.5 / 6)
    assert auroc(FAILED, np.full(5, 0.3)) == 0.5


def test_bad_inputs_are_refused_naming_them():
    with pytest.raises(DatasetError, match="must be booleans"):
        binary_metrics(np.array([1, 0]), np.array([0.1, 0.2]))
    with pytest.raises(DatasetError, match="one length"):
        auroc(FAILED, np.zeros(4))
