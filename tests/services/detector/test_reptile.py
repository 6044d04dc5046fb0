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


def test_fine_tune_labels_the_end_phase_one():
    assert reptile.fine_tune_labels(np.array([0, 1, 2, 0, 1, 2])).tolist() == [0, 0, 1, 0, 0, 1]
    with pytest.raises(DatasetError, match="phase must lie in"):
        reptile.fine_tune_labels(np.array([0, 3]))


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


def test_fine_tuning_the_head_only_keeps_the_encoder_as_pre_trained(detect_config, windows):
    x, y = windows
    pre = pretrain_detect_model(
        detect_config, x, y, _phases(y), ReptileConfig(iterations=5, shots=8), features=FEATURES
    ).model
    labels = (y == 1).astype(np.int64)
    tuned, losses = reptile.fine_tune(pre, x, labels, FineTuneConfig(steps=10, head_only=True))
    weights, tuned_weights = pre.state_dict(), tuned.state_dict()
    changed = {k for k in weights if not torch.equal(weights[k], tuned_weights[k])}
    assert changed == {"out.weight", "out.bias"}
    assert np.mean(losses[-3:]) < np.mean(losses[:3])
    assert all(p.grad is None for name, p in tuned.named_parameters() if not name.startswith("out."))
    assert all(p.requires_grad for p in tuned.parameters()) and not tuned.training


def _ends_of(action: np.ndarray) -> np.ndarray:
    """Every third window an end window: success, failure alternating (the rest no end)."""
    ends = np.full(len(action), reptile.NOT_AN_END)
    ends[::3] = np.arange(len(ends[::3])) % 2
    return ends


def test_an_outcome_task_is_one_actions_successful_ends_against_its_failed_ends():
    action = np.repeat([0, 1, 2], 12)
    phase = np.tile(np.arange(12) % 3, 3)
    ends = _ends_of(action)
    rng = np.random.default_rng(0)
    only = reptile.TaskSampler(action, phase, ends, outcome_share=1.0)
    for _ in range(20):
        index, labels = only.sample(rng).batch(rng, 4)
        assert len(set(action[index].tolist())) == 1
        assert (ends[index] == labels).all()
    mixed = reptile.TaskSampler(action, phase, ends, outcome_share=0.5)
    tasks = [mixed.sample(rng) for _ in range(200)]
    outcome = [(ends[t.positive] == 1).all() and (ends[t.negative] == 0).all() for t in tasks]
    assert 60 < sum(outcome) < 140
    seeds = [t for t, is_outcome in zip(tasks, outcome, strict=True) if not is_outcome]
    assert all((ends[np.concatenate(t)] == reptile.NOT_AN_END).all() for t in seeds)  # end windows stay out


def test_outcome_tasks_need_an_action_with_both_outcomes():
    action, phase = np.repeat([0, 1], 6), np.tile(np.arange(6) % 3, 2)
    ends = np.where(np.arange(12) % 3 == 0, 1, reptile.NOT_AN_END)  # successes only
    with pytest.raises(DatasetError, match="successes and failures"):
        reptile.TaskSampler(action, phase, ends, outcome_share=0.5)
    with pytest.raises(DatasetError, match="ends must be"):
        reptile.TaskSampler(action, phase, np.full(12, 2), outcome_share=0.5)


def test_balanced_fine_tuning_batches_hold_half_of_each_class_however_rare():
    y = torch.from_numpy((np.arange(200) < 6).astype(np.int64))  # 6 positives in 200
    x = torch.arange(200.0)[:, None]
    rng = np.random.default_rng(0)
    _, by = reptile.fine_tune_batch(x, y, rng, 64, balanced=True)
    assert len(by) == 64 and int(by.sum()) == 32
    _, by = reptile.fine_tune_batch(x, y, rng, 64)
    assert int(by.sum()) < 16
    bx, _ = reptile.fine_tune_batch(x, y, rng, 0, balanced=True)
    assert len(bx) == 200


def test_pretraining_records_the_share_of_outcome_tasks_it_drew(detect_config, windows):
    x, y = windows
    config = ReptileConfig(iterations=4, shots=4, outcome_tasks=0.5)
    with_ends = pretrain_detect_model(
        detect_config, x, y, _phases(y), config, features=FEATURES, ends=_ends_of(y)
    )
    assert with_ends.checkpoint.training["outcome_tasks"] == 0.5
    seeds_only = pretrain_detect_model(detect_config, x, y, _phases(y), config, features=FEATURES)
    assert seeds_only.checkpoint.training["outcome_tasks"] == 0.0
