"""Reptile: the outer step, the binary tasks of (action, phase) groups, and the seed's fine-tuning."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from services.detector import reptile
from services.detector.config import FineTuneConfig, ReptileConfig
from services.detector.errors import DatasetError
from services.detector.models import DetectModel
from services.detector.training import pretrain_detect_model
from services.detector.windows import END
from tests.services.detector.synthetic import FEATURES


def _distance(a: list[torch.Tensor], b: list[torch.Tensor]) -> float:
    return float(torch.sqrt(sum(((x - y) ** 2).sum() for x, y in zip(a, b, strict=True))))


def _phases(y: np.ndarray) -> np.ndarray:
    return np.arange(len(y)) % 3


def test_outer_update_moves_the_weights_toward_the_inner_loop_weights(detect_config, windows):
    x, y = windows
    model = DetectModel(detect_config)
    rng = np.random.default_rng(0)
    theta = reptile.snapshot(model)
    task = reptile.TaskSampler(y, _phases(y)).sample(rng)
    optimizer = reptile.inner_optimizer(model, 1e-2)
    reptile.inner_loop(model, optimizer, torch.from_numpy(x), task, rng, steps=3, shots=8)
    phi = reptile.snapshot(model)
    before = _distance(theta, phi)
    assert before > 0
    reptile.outer_update(model, theta, 0.3)
    after = reptile.snapshot(model)
    assert _distance(after, phi) < before
    assert _distance(after, phi) == pytest.approx(0.7 * before, rel=1e-4)
    assert _distance(after, theta) == pytest.approx(0.3 * before, rel=1e-4)


def test_outer_step_anneals_linearly_to_its_final_value():
    assert reptile.anneal(0, 100, 1.0, 0.0) == 1.0
    assert reptile.anneal(50, 100, 1.0, 0.0) == pytest.approx(0.5)
    assert reptile.anneal(100, 100, 0.5, 0.1) == pytest.approx(0.1)


def test_a_task_pairs_two_different_action_phase_groups_labelled_one_and_zero():
    action = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2])
    phase = np.array([0, 1, 2] * 3)
    sampler = reptile.TaskSampler(action, phase)
    rng = np.random.default_rng(1)
    for _ in range(20):
        task = sampler.sample(rng)
        index, labels = task.batch(rng, 4)
        groups = {(int(action[i]), int(phase[i])) for i in index}
        assert len(groups) == 2
        assert {(int(action[i]), int(phase[i])) for i in index[labels == 1]} != {
            (int(action[i]), int(phase[i])) for i in index[labels == 0]
        }
        assert labels.tolist() == [1] * 4 + [0] * 4


def test_one_group_is_no_task():
    with pytest.raises(DatasetError, match="at least two"):
        reptile.TaskSampler(np.zeros(5, np.int64), np.full(5, END))


def test_pretraining_refuses_labels_that_are_not_one_per_window(detect_config, windows):
    x, y = windows
    config = ReptileConfig(iterations=1, shots=4)
    with pytest.raises(DatasetError, match=r"action must have shape \(128,\), one per window; got \(127,\)"):
        pretrain_detect_model(detect_config, x, y[:-1], _phases(y)[:-1], config, features=FEATURES)
    with pytest.raises(DatasetError, match=r"phase must have shape \(128,\), one per window; got \(130,\)"):
        pretrain_detect_model(detect_config, x, y, np.arange(130) % 3, config, features=FEATURES)


def test_fine_tune_labels_the_end_phase_one_and_a_failed_executions_end_zero():
    phase = np.array([0, 1, 2, 0, 1, 2])
    assert reptile.fine_tune_labels(phase).tolist() == [0, 0, 1, 0, 0, 1]
    success = np.array([True] * 3 + [False] * 3)
    assert reptile.fine_tune_labels(phase, success).tolist() == [0, 0, 1, 0, 0, 0]
    with pytest.raises(DatasetError, match="success must be a bool array"):
        reptile.fine_tune_labels(phase, np.ones(6))


def test_fine_tuning_a_reptile_model_in_ten_steps_lowers_its_loss_and_keeps_the_pretrained(
    detect_config, windows
):
    x, y = windows
    pre = pretrain_detect_model(
        detect_config, x, y, _phases(y), ReptileConfig(iterations=20, shots=8), features=FEATURES
    )
    before = [p.clone() for p in pre.model.parameters()]
    labels = (y == 1).astype(np.int64)
    tuned, losses = reptile.fine_tune(pre.model, x, labels, FineTuneConfig(steps=10))
    assert len(losses) == 10
    assert np.mean(losses[-3:]) < np.mean(losses[:3])
    assert all(torch.equal(a, b) for a, b in zip(before, pre.model.parameters(), strict=True))
    assert not tuned.training
