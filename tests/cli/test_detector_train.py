"""``rtamp detector train`` refuses what it cannot train from or write into, naming the path and the fix,
before it trains anything (the training itself: tests/services/detector/test_pipeline.py)."""

from __future__ import annotations

import json
import shutil

import pytest
import torch
from typer.testing import CliRunner

from cli.main import app
from services.detector.bundle import ACTION_FILE
from services.detector.checkpoint import Checkpoint, save_checkpoint
from services.detector.config import ActionModelConfig
from services.detector.labels import label_map
from services.detector.models import build_model
from tests.services.detector.tiny import FEATURES, write_tiny_dataset, write_tiny_demos

runner = CliRunner()


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("inputs")
    return write_tiny_dataset(root / "data"), write_tiny_demos(root / "demos")


def _train(*args: str):
    return runner.invoke(app, ["detector", "train", *args])


@pytest.mark.parametrize(("missing", "command"), [("data", "collect"), ("demos", "demos")])
def test_missing_data_is_refused_naming_the_path_and_the_command_that_makes_it(
    inputs, tmp_path, missing, command
):
    data, demos = inputs
    paths = {"data": data, "demos": demos, missing: tmp_path / "none"}
    done = _train("--data", str(paths["data"]), "--demos", str(paths["demos"]), "--out", str(tmp_path / "m"))
    assert done.exit_code == 2
    assert f"rtamp detector {command} --out {tmp_path / 'none'}" in done.output and "--quick" in done.output
    assert not (tmp_path / "m").exists()


def test_data_it_cannot_train_from_is_refused_before_force_replaces_the_model(inputs, tmp_path):
    data, demos = inputs
    model = tmp_path / "model"
    model.mkdir()
    (model / "model.json").write_text("{}")
    twice = _train(
        "--data", str(data), "--data", str(data), "--demos", str(demos), "--out", str(model), "--force"
    )
    assert twice.exit_code == 2 and "is given more than once" in twice.output
    stale = tmp_path / "stale"
    shutil.copytree(data, stale)
    manifest = json.loads((stale / "manifest.json").read_text())
    (stale / "manifest.json").write_text(json.dumps({**manifest, "robot": "openarm"}))
    old = _train("--data", str(stale), "--demos", str(demos), "--out", str(model), "--force")
    assert old.exit_code == 2 and "state vector" in old.output and "collect it again" in old.output
    assert (model / "model.json").read_text() == "{}"


def test_every_dataset_given_is_checked_and_quick_takes_one(inputs, tmp_path):
    data, demos = inputs
    both = ["--data", str(data), "--data", str(tmp_path / "none")]
    done = _train(*both, "--demos", str(demos), "--out", str(tmp_path / "m"))
    assert done.exit_code == 2 and f"rtamp detector collect --out {tmp_path / 'none'}" in done.output
    quick = _train("--quick", *both, "--demos", str(demos), "--out", str(tmp_path / "m"))
    assert quick.exit_code == 2 and "give one --data" in quick.output
    assert not (tmp_path / "m").exists()


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--quick", "--paper"], "choose one"),
        ([], "is not empty; choose another --out, --resume to continue it or --force"),
        (["--force"], "not a model directory, so --force leaves it alone"),
        (["--resume", "--force"], "choose one"),
    ],
)
def test_a_model_directory_in_the_way_or_clashing_flags_are_refused(inputs, tmp_path, flags, message):
    data, demos = inputs
    (tmp_path / "notes.txt").write_text("mine")
    done = _train("--data", str(data), "--demos", str(demos), "--out", str(tmp_path), *flags)
    assert done.exit_code == 2 and message in done.output
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


def test_resuming_a_run_of_another_architecture_is_refused_naming_the_field(inputs, tmp_path):
    data, demos = inputs
    labels = label_map().labels
    config = ActionModelConfig(n_features=len(FEATURES), n_labels=len(labels), downsample=4, hidden=16)
    torch.manual_seed(0)
    save_checkpoint(
        tmp_path / ACTION_FILE,
        Checkpoint(config, tuple(FEATURES), labels, build_model(config).state_dict(), resume={}),
    )
    done = _train("--data", str(data), "--demos", str(demos), "--out", str(tmp_path), "--resume")
    assert done.exit_code == 2
    assert (
        "action.pt does not fit: architecture differs: hidden 16 in the checkpoint, 128 expected"
        in done.output
    )
