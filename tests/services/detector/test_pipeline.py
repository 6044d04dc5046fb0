"""One training run on a tiny dataset: a model directory the bundle loads, fine-tuned models that differ from
the pre-trained one, ``model.json`` saying what made them; a resumed run ends with an uninterrupted one's
weights; a directory in the way is refused."""

from __future__ import annotations

import dataclasses

import msgspec
import pytest
import torch

from cli.detector.collect.store import load_dataset, load_datasets, load_demos
from services.detector.bundle import PRETRAINED_FILE, load_bundle, model_file, read_bundle_manifest
from services.detector.checkpoint import load_checkpoint
from services.detector.config import (
    ActionModelConfig,
    DetectModelConfig,
    FineTuneConfig,
    Preset,
    ReptileConfig,
    SupervisedConfig,
)
from services.detector.errors import DatasetError, DetectorError
from services.detector.inputs import detect_names
from services.detector.pipeline import RUN_FILE, STAGES, prepare_model_dir, train_bundle
from tests.services.detector.conftest import WINDOW
from tests.services.detector.tiny import ACTIONS, FEATURES, write_tiny_dataset, write_tiny_demos

TINY = Preset(
    name="tiny",
    downsample=2,
    window_stride=10,
    action=SupervisedConfig(steps=60, lr=3e-3, save_every=20),
    reptile=ReptileConfig(iterations=30, shots=4, save_every=10),
    fine_tune=FineTuneConfig(),
    fine_tune_executions=FineTuneConfig(batch_size=32),
    scratch=SupervisedConfig(steps=40, lr=3e-3, save_every=20, balanced=True),
)
N_LABELS = 8
CONFIGS = {
    "action_config": ActionModelConfig(
        n_features=len(FEATURES), n_labels=N_LABELS, window=WINDOW, downsample=2, hidden=16, fc=(16, 8)
    ),
    "detect_config": DetectModelConfig(
        n_features=len(detect_names(FEATURES)),
        window=WINDOW,
        downsample=2,
        d_model=16,
        heads=4,
        feedforward=16,
        layers=1,
    ),
}


class Stop(Exception):
    """Stands for a kill in the middle of a run."""


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("inputs")
    return load_dataset(write_tiny_dataset(root / "data")), load_demos(write_tiny_demos(root / "demos"))


@pytest.fixture(scope="module")
def trained(inputs, tmp_path_factory):
    out = tmp_path_factory.mktemp("model")
    heard = []
    info = train_bundle(*inputs, out, TINY, seed=1, progress=heard.append, demos_path="demos", **CONFIGS)
    return out, info, heard


def test_a_run_writes_a_model_directory_the_bundle_loads(trained):
    out, info, _ = trained
    bundle = load_bundle(out, features=FEATURES)
    assert bundle.action is not None and bundle.features == tuple(FEATURES)
    found = {label for s in info["segmentation"]["sequences"] for label in s["found"]} - {"idle"}
    assert set(bundle.tuned["demos"]) == found and found <= set(ACTIONS) and len(found) >= 3
    assert set(bundle.tuned["executions"]) == set(bundle.tuned["scratch"]) == set(ACTIONS)
    for label in ACTIONS:
        scratch = load_checkpoint(out / model_file(label, "scratch"))
        assert (scratch.action, scratch.step, scratch.training["balanced"]) == (label, 40, True)
    assert read_bundle_manifest(out) == info
    assert set(info["versions"]) == {p.name for p in out.glob("*.pt")}


def test_fine_tuned_models_differ_from_the_pre_trained_one_and_from_each_other(trained):
    out, _, _ = trained
    bundle = load_bundle(out)
    base = bundle.pretrained.state_dict()
    seen = set()
    for source in ("demos", "executions"):
        for label in bundle.tuned[source]:
            model, version = bundle.judge(label, source)
            assert version != bundle.checkpoints[PRETRAINED_FILE].version and version not in seen
            seen.add(version)
            weights = model.state_dict()
            assert any(not torch.equal(weights[k], base[k]) for k in base)
    # no pour in the data: the pre-trained one judges
    assert bundle.judge("pour", "executions")[0] is bundle.pretrained


def test_model_json_says_what_made_the_models(trained, inputs):
    _, info, heard = trained
    assert info["preset"]["name"] == "tiny" and info["seed"] == 1 and info["window"] == WINDOW
    random = info["data"]["random"]
    assert (random["paths"], random["seeds"], random["episodes"]) == ([str(inputs[0].path)], [0], 4)
    assert random["by_label"]["pick"] == {"executions": 4, "success": 3, "failure": 1}
    assert info["data"]["demos"] == {
        "path": "demos",
        "seed": 1,
        "demos": 2,
        "samples": info["data"]["demos"]["samples"],
    }
    assert 0.0 <= info["segmentation"]["accuracy"] <= 1.0
    assert set(info["timing"]) == {f"{s}_s" for s in STAGES} | {"total_s"}
    pick = info["files"][model_file("pick", "executions")]
    assert pick["windows"] > pick["positives"] > 0 and "loss" in pick["metrics"]
    assert [p.stage for p in heard if p.step == p.total] == [
        "action",
        "reptile",
        "demos",
        "executions",
        "scratch",
    ]


def test_a_resumed_run_ends_with_the_weights_of_an_uninterrupted_one(trained, inputs, tmp_path):
    _, info, _ = trained

    def kill_in_reptile(p):
        if p.stage == "reptile" and p.step == 15:
            raise Stop

    with pytest.raises(Stop):
        train_bundle(*inputs, tmp_path, TINY, seed=1, progress=kill_in_reptile, **CONFIGS)
    assert load_checkpoint(tmp_path / PRETRAINED_FILE).step == 10
    with pytest.raises(DetectorError, match="not empty; choose another --out, --resume"):
        prepare_model_dir(tmp_path)
    resumed = train_bundle(
        *inputs, prepare_model_dir(tmp_path, resume=True), TINY, seed=1, resume=True, **CONFIGS
    )
    assert resumed["versions"] == info["versions"]


def test_a_resume_on_other_data_is_refused_naming_what_differs(trained, inputs, tmp_path):
    data, demos = inputs

    def kill_in_action(p):
        if p.stage == "action" and p.step == 25:
            raise Stop

    with pytest.raises(Stop):
        train_bundle(data, demos, tmp_path, TINY, seed=1, progress=kill_in_action, **CONFIGS)
    config = {**data.manifest["config"], "seed": 9}
    other = dataclasses.replace(data, manifest={**data.manifest, "config": config})
    with pytest.raises(DetectorError, match=r"started on other data.*random seeds \[0\] then, \[9\] now"):
        train_bundle(other, demos, tmp_path, TINY, seed=1, resume=True, **CONFIGS)
    assert load_checkpoint(tmp_path / "action.pt").step == 20
    moved = dataclasses.replace(data, path=tmp_path / "elsewhere")  # the same data, found elsewhere
    resumed = train_bundle(moved, demos, tmp_path, TINY, seed=1, resume=True, **CONFIGS)
    assert resumed["versions"] == trained[1]["versions"]


def test_a_run_trains_on_several_datasets_and_says_which(inputs, tmp_path):
    more = write_tiny_dataset(tmp_path / "more", episodes=2, seed=5)
    data = load_datasets([inputs[0].path, more])
    info = train_bundle(data, inputs[1], tmp_path / "model", TINY, seed=1, **CONFIGS)
    random = info["data"]["random"]
    assert (random["paths"], random["seeds"]) == ([str(inputs[0].path), str(more)], [0, 5])
    assert (random["episodes"], random["executions"]) == (6, 24)
    assert info["files"][model_file("pick", "executions")]["windows"] == 6 * TINY.end_windows


def test_a_run_that_left_only_its_run_file_is_refused_on_resume_if_unreadable_and_forced_away(
    inputs, tmp_path
):
    (tmp_path / RUN_FILE).write_text("{not json")
    with pytest.raises(DetectorError, match=r"run\.json is unreadable"):
        train_bundle(*inputs, tmp_path, TINY, seed=1, resume=True, **CONFIGS)
    assert not any(prepare_model_dir(tmp_path, force=True).iterdir())


def test_a_directory_in_the_way_is_refused_naming_what_to_do(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(DetectorError, match="not a model directory, so --force leaves it alone"):
        prepare_model_dir(tmp_path, force=True)
    with pytest.raises(DetectorError, match="choose one"):
        prepare_model_dir(tmp_path, resume=True, force=True)
    (tmp_path / PRETRAINED_FILE).write_text("")
    assert not any(prepare_model_dir(tmp_path, force=True).iterdir())


def test_demonstrations_of_other_features_are_refused(inputs, tmp_path):
    data, demos = inputs
    other = demos._replace(manifest={**demos.manifest, "features": FEATURES[::-1]})
    with pytest.raises(DatasetError, match="demonstrations' features differ"):
        train_bundle(data, other, tmp_path, TINY, **CONFIGS)


def test_a_detect_model_without_room_for_the_execution_inputs_is_refused_before_training(inputs, tmp_path):
    data, demos = inputs
    state_only = msgspec.structs.replace(CONFIGS["detect_config"], n_features=len(FEATURES))
    configs = {**CONFIGS, "detect_config": state_only}
    refusal = r"takes 6 inputs; .* 6 features and their execution's 4 .* are 10"
    with pytest.raises(DetectorError, match=refusal):
        train_bundle(data, demos, tmp_path / "out", TINY, **configs)
    assert not (tmp_path / "out").exists()
