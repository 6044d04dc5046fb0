"""Checkpoints: a round trip keeps the model's judgements; one that does not fit is refused naming what
differs; a training run resumed from its last checkpoint ends where an uninterrupted one does."""

from __future__ import annotations

import dataclasses

import msgspec
import numpy as np
import pytest
import torch

from services.detector.checkpoint import Checkpoint, load_checkpoint, load_model, save_checkpoint
from services.detector.config import FineTuneConfig, ReptileConfig, SupervisedConfig
from services.detector.errors import CheckpointError
from services.detector.models import ActionModel, probabilities
from services.detector.training import fine_tune_detect_model, pretrain_detect_model, train_supervised
from tests.services.detector.synthetic import FEATURES, LABELS

TRAIN = SupervisedConfig(steps=6, batch_size=16, lr=3e-3, save_every=3)


class Crash(Exception):
    """What kills a training run half way in these tests."""


def _crash_at(step: int):
    def progress(p):
        if p.step == step:
            raise Crash

    return progress


@pytest.fixture
def saved(tmp_path, action_config) -> Checkpoint:
    model = ActionModel(action_config)
    return save_checkpoint(
        tmp_path / "action.pt",
        Checkpoint(
            model=action_config, features=tuple(FEATURES), labels=tuple(LABELS), state_dict=model.state_dict()
        ),
    )


def test_a_checkpoint_round_trip_keeps_what_the_model_says(tmp_path, action_config, windows):
    result = train_supervised(
        action_config, *windows, TRAIN, features=FEATURES, labels=LABELS, save_to=tmp_path / "a.pt"
    )
    model, checkpoint = load_model(tmp_path / "a.pt", kind="action", features=FEATURES, labels=LABELS)
    np.testing.assert_array_equal(
        probabilities(model, windows[0][:8]), probabilities(result.model, windows[0][:8])
    )
    assert checkpoint.model == action_config
    assert checkpoint.step == 6
    assert checkpoint.version == result.checkpoint.version
    assert checkpoint.version.startswith("action@6-")
    assert checkpoint.training["lr"] == 3e-3
    assert set(checkpoint.metrics) == {"loss", "train_accuracy"}


def test_a_fine_tuned_checkpoint_has_its_own_version_and_its_own_loss(tmp_path, detect_config, windows):
    x, y = windows
    pre = pretrain_detect_model(
        detect_config,
        x,
        y,
        np.arange(len(y)) % 3,
        ReptileConfig(iterations=6, shots=4),
        features=FEATURES,
        save_to=tmp_path / "pre.pt",
    ).checkpoint
    labels = (y == 1).astype(np.int64)
    tuned = fine_tune_detect_model(
        pre, x, labels, FineTuneConfig(steps=4), action="a1", save_to=tmp_path / "a1.pt"
    )
    found = load_checkpoint(tmp_path / "a1.pt", kind="detect")
    assert pre.version.startswith("detect@6-")
    assert found.version == tuned.checkpoint.version
    assert found.version.startswith("detect@10-")
    assert (found.action, found.training["pretrained"]) == ("a1", pre.version)
    # the loss recorded is the tuned model's on the windows it was tuned on, not the last step's before it
    with torch.no_grad():
        loss = torch.nn.functional.cross_entropy(tuned.model(torch.from_numpy(x)), torch.from_numpy(labels))
    assert found.metrics["loss"] == pytest.approx(float(loss), rel=1e-4)
    assert set(found.metrics) == {"loss", "train_accuracy"}


def test_fine_tuning_an_action_model_is_refused(saved, windows):
    with pytest.raises(CheckpointError, match="needs a pre-trained detect model; got an action model"):
        fine_tune_detect_model(saved, windows[0], windows[1] % 2, FineTuneConfig(), action="a1")


def test_other_features_are_refused_naming_them(saved, tmp_path):
    other = [*FEATURES[:-1], "gripper_effort"]
    with pytest.raises(
        CheckpointError, match=r"features differ.*missing \['gripper_effort'\].*not expected \['f3'\]"
    ):
        load_checkpoint(tmp_path / "action.pt", features=other)
    with pytest.raises(CheckpointError, match="the checkpoint has 4, expected 3"):
        load_checkpoint(tmp_path / "action.pt", features=FEATURES[:3])
    with pytest.raises(CheckpointError, match="order differs at position 0: 'f0' in the checkpoint, 'f1'"):
        load_checkpoint(tmp_path / "action.pt", features=[FEATURES[1], FEATURES[0], *FEATURES[2:]])


def test_other_labels_are_refused_naming_them(saved, tmp_path):
    with pytest.raises(CheckpointError, match=r"labels differ.*missing \['place'\]"):
        load_checkpoint(tmp_path / "action.pt", labels=[*LABELS[:2], "place"])


def test_another_architecture_or_kind_is_refused_naming_the_field(saved, tmp_path, action_config):
    wider = msgspec.structs.replace(action_config, hidden=32)
    with pytest.raises(
        CheckpointError, match="architecture differs: hidden 16 in the checkpoint, 32 expected"
    ):
        load_checkpoint(tmp_path / "action.pt", model=wider)
    with pytest.raises(CheckpointError, match="it holds an action model, expected a detect model"):
        load_checkpoint(tmp_path / "action.pt", kind="detect")


def test_weights_that_do_not_fit_the_code_are_refused_naming_the_keys(tmp_path, saved):
    state = {k: v for k, v in saved.state_dict.items() if k != "out.bias"}
    state["blocks.0.0.weight"] = torch.zeros(3, 3)
    save_checkpoint(tmp_path / "cut.pt", dataclasses.replace(saved, state_dict=state))
    with pytest.raises(
        CheckpointError, match=r"missing \['out.bias'\].*blocks.0.0.weight \(3, 3\) in the checkpoint"
    ):
        load_model(tmp_path / "cut.pt")


def test_another_format_version_or_a_foreign_file_is_refused(tmp_path, saved):
    data = torch.load(tmp_path / "action.pt", weights_only=True)
    torch.save({**data, "format_version": 1}, tmp_path / "old.pt")
    with pytest.raises(CheckpointError, match="format version 1; this code reads version 2"):
        load_checkpoint(tmp_path / "old.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="is not a detector checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
    (tmp_path / "text.pt").write_text("hello")
    with pytest.raises(CheckpointError, match="is not a detector checkpoint"):
        load_checkpoint(tmp_path / "text.pt")
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


def test_a_checkpoint_lacking_a_key_is_refused_naming_it(tmp_path, saved):
    data = torch.load(tmp_path / "action.pt", weights_only=True)
    del data["labels"], data["step"]
    torch.save(data, tmp_path / "cut.pt")
    with pytest.raises(CheckpointError, match=r"cut.pt: checkpoint lacks \['labels', 'step'\]"):
        load_checkpoint(tmp_path / "cut.pt")


def test_a_resumed_supervised_run_ends_where_an_uninterrupted_one_does(tmp_path, action_config, windows):
    whole = train_supervised(action_config, *windows, TRAIN, features=FEATURES, labels=LABELS)
    path = tmp_path / "run.pt"
    with pytest.raises(Crash):
        train_supervised(
            action_config,
            *windows,
            TRAIN,
            features=FEATURES,
            labels=LABELS,
            save_to=path,
            progress=_crash_at(4),
        )
    assert load_checkpoint(path).step == 3
    resumed = train_supervised(
        action_config, *windows, TRAIN, features=FEATURES, labels=LABELS, save_to=path, resume=True
    )
    assert len(resumed.losses) == 3
    assert resumed.losses == whole.losses[3:]
    for key, value in whole.model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[key]), key


def test_a_resumed_reptile_run_ends_where_an_uninterrupted_one_does(tmp_path, detect_config, windows):
    x, y = windows
    phase = np.arange(len(y)) % 3
    config = ReptileConfig(iterations=6, shots=4, save_every=3)
    whole = pretrain_detect_model(detect_config, x, y, phase, config, features=FEATURES)
    path = tmp_path / "reptile.pt"
    with pytest.raises(Crash):
        pretrain_detect_model(
            detect_config, x, y, phase, config, features=FEATURES, save_to=path, progress=_crash_at(4)
        )
    resumed = pretrain_detect_model(
        detect_config, x, y, phase, config, features=FEATURES, save_to=path, resume=True
    )
    assert resumed.losses == whole.losses[3:]
    for key, value in whole.model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[key]), key


def test_resuming_with_another_training_config_is_refused_naming_the_field(tmp_path, action_config, windows):
    path = tmp_path / "run.pt"
    train_supervised(action_config, *windows, TRAIN, features=FEATURES, labels=LABELS, save_to=path)
    faster = msgspec.structs.replace(TRAIN, lr=1e-2)
    with pytest.raises(CheckpointError, match=r"lr 0\.003 in the checkpoint, 0\.01 now"):
        train_supervised(
            action_config, *windows, faster, features=FEATURES, labels=LABELS, save_to=path, resume=True
        )


def test_resuming_without_a_checkpoint_is_refused(tmp_path, action_config, windows):
    with pytest.raises(CheckpointError, match="no checkpoint to resume from"):
        train_supervised(
            action_config,
            *windows,
            TRAIN,
            features=FEATURES,
            labels=LABELS,
            save_to=tmp_path / "x.pt",
            resume=True,
        )
