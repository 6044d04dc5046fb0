"""A model directory: the models of each source by label, the pre-trained one for a label without its own;
a missing directory, other features or a file named for another label are refused naming what is wrong."""

from __future__ import annotations

import dataclasses
import json

import msgspec
import pytest
import torch

from services.detector.bundle import (
    ACTION_FILE,
    MANIFEST,
    PRETRAINED_FILE,
    load_bundle,
    model_file,
    read_bundle_manifest,
    write_bundle_manifest,
)
from services.detector.checkpoint import Checkpoint, save_checkpoint
from services.detector.config import DETECT_LABELS
from services.detector.errors import CheckpointError
from services.detector.inputs import detect_names
from services.detector.models import build_model
from tests.services.detector.synthetic import FEATURES, LABELS

DETECT_FEATURES = detect_names(FEATURES)


def _save(path, config, *, features=DETECT_FEATURES, labels=DETECT_LABELS, action="", seed=0):
    torch.manual_seed(seed)
    model = build_model(config)
    checkpoint = Checkpoint(config, tuple(features), tuple(labels), model.state_dict(), action=action)
    return save_checkpoint(path, checkpoint)


@pytest.fixture
def detect(detect_config):
    """A Detect Model's config for this state vector: it reads its execution's inputs after it."""
    return msgspec.structs.replace(detect_config, n_features=len(DETECT_FEATURES))


@pytest.fixture
def directory(tmp_path, detect, action_config):
    _save(tmp_path / PRETRAINED_FILE, detect)
    _save(tmp_path / model_file("pick"), detect, action="pick", seed=1)
    _save(tmp_path / model_file("pick", "executions"), detect, action="pick", seed=2)
    _save(tmp_path / model_file("place", "scratch"), detect, action="place", seed=3)
    _save(tmp_path / ACTION_FILE, action_config, features=FEATURES, labels=LABELS)
    return tmp_path


def test_each_label_is_judged_by_its_own_model_of_the_source_asked_for(directory):
    bundle = load_bundle(directory, features=FEATURES, labels=tuple(LABELS))
    versions = {name: c.version for name, c in bundle.checkpoints.items()}
    assert bundle.judge("pick", "demos")[1] == versions[model_file("pick")]
    assert bundle.judge("pick", "executions")[1] == versions[model_file("pick", "executions")]
    assert bundle.judge("place", "scratch")[1] == versions[model_file("place", "scratch")]
    assert bundle.judge("place", "demos") == (bundle.pretrained, versions[PRETRAINED_FILE])
    assert bundle.action is not None and not bundle.pretrained.training


def test_a_missing_directory_or_pre_trained_model_is_refused(tmp_path):
    with pytest.raises(CheckpointError, match=r"not a detector model directory \(no such directory"):
        load_bundle(tmp_path / "none")
    with pytest.raises(CheckpointError, match=r"no detect\.pt in it; run `rtamp detector train`"):
        load_bundle(tmp_path)


def test_other_features_are_refused_naming_them(directory):
    with pytest.raises(
        CheckpointError, match=r"detect\.pt does not fit: features differ: .*missing \['g0'\]"
    ):
        load_bundle(directory, features=["g0", *FEATURES[1:]])


def test_a_checkpoint_named_for_another_label_is_refused(directory, detect):
    _save(directory / model_file("move"), detect, action="place")
    with pytest.raises(CheckpointError, match=r"detect-move\.pt judges 'place', its name says 'move'"):
        load_bundle(directory)


def test_a_checkpoint_reading_other_features_than_the_pre_trained_one_is_refused(directory, detect):
    other = _save(directory / model_file("move"), detect, action="move")
    renamed = dataclasses.replace(other, features=tuple(f"x{i}" for i in range(len(DETECT_FEATURES))))
    save_checkpoint(directory / model_file("move"), renamed)
    with pytest.raises(CheckpointError, match=r"detect-move\.pt does not fit: features differ"):
        load_bundle(directory)


def test_a_detect_model_without_its_executions_inputs_is_refused_saying_to_train_again(
    tmp_path, detect_config
):
    _save(tmp_path / PRETRAINED_FILE, detect_config, features=FEATURES)
    refusal = r"object_from_start.log_distance after the state vector .*`rtamp detector train --force --out "
    for features in (FEATURES, None):
        with pytest.raises(CheckpointError, match=refusal):
            load_bundle(tmp_path, features=features)


def test_the_manifest_holds_every_files_version_and_is_checked_when_read(directory):
    write_bundle_manifest(directory, {"seed": 3})
    data = read_bundle_manifest(directory)
    bundle = load_bundle(directory)
    assert data["seed"] == 3 and data["versions"] == {k: c.version for k, c in bundle.checkpoints.items()}
    (directory / MANIFEST).write_text(json.dumps({**data, "format": "other"}))
    with pytest.raises(CheckpointError, match="format 'other', expected 'rtamp-detector-model'"):
        read_bundle_manifest(directory)
    (directory / MANIFEST).unlink()
    with pytest.raises(CheckpointError, match="missing"):
        read_bundle_manifest(directory)
