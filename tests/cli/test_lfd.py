"""``rtamp lfd run``: refusals name the command that makes what is missing; a small Action Model trained on
the demonstrations segments them into the sequence learned; one run on a stack of its own learns the
recorded demonstrations (true segments) and puts the bottle on the coaster."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.detector.collect.config import DemoConfig
from cli.detector.collect.demos import record_demos
from cli.detector.collect.store import load_demos
from cli.lfd.session import learned_from
from cli.main import app
from services.detector.bundle import ACTION_FILE, PRETRAINED_FILE
from services.detector.config import DETECT_LABELS, ActionModelConfig, DetectModelConfig, SupervisedConfig
from services.detector.inputs import detect_names, execution_inputs
from services.detector.labels import label_map
from services.detector.training import train_supervised
from services.detector.windows import sliding_windows
from services.planner.hybrid import HybridPlanner

RTAMP = str(Path(sys.executable).parent / "rtamp")
SEQUENCE = ["move", "pick", "transport", "place"]
runner = CliRunner()


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("demos")
    record_demos(DemoConfig(n=5, seed=0), out, planner=HybridPlanner())
    return out


def _windows(demos_dir: Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Windows of 40 samples every 5 over the demonstrations, labelled with their true segments."""
    demos, labels = load_demos(demos_dir), label_map().labels
    xs, ys = [], []
    for trajectory, segments in zip(demos.trajectories, demos.segments, strict=True):
        per_sample = np.zeros(len(trajectory), dtype=np.int64)
        for label, start, stop in segments:
            per_sample[start:stop] = labels.index(label)
        windows, ends = sliding_windows(trajectory, 40, 5)
        xs.append(windows)
        ys.append(per_sample[ends])
    return np.concatenate(xs), np.concatenate(ys), list(demos.manifest["features"])


def _detect_model(out: Path, x: np.ndarray, features: list[str]) -> str:
    """A one-step Detect Model (a model directory needs one, the segmentation does not use it); its
    version. Its windows are the demonstrations' with their execution inputs."""
    inputs = np.stack([execution_inputs(window, features) for window in x[:8]])
    names = list(detect_names(features))
    config = DetectModelConfig(
        n_features=len(names), window=40, downsample=2, d_model=16, heads=4, feedforward=16, layers=1
    )
    steps = SupervisedConfig(steps=1, batch_size=4)
    y = np.arange(8) % 2
    trained = train_supervised(
        config, inputs, y, steps, features=names, labels=list(DETECT_LABELS), save_to=out / PRETRAINED_FILE
    )
    return trained.checkpoint.version


def test_the_action_models_segments_give_the_demonstrated_sequence(tmp_path, demos):
    x, y, features = _windows(demos)
    labels = list(label_map().labels)
    config = ActionModelConfig(
        n_features=len(features), n_labels=len(labels), window=40, downsample=2, hidden=16, fc=(16, 8)
    )
    steps = SupervisedConfig(steps=600, batch_size=32, lr=3e-3)
    train_supervised(config, x, y, steps, features=features, labels=labels, save_to=tmp_path / ACTION_FILE)
    _detect_model(tmp_path, x, features)
    learned = learned_from(demos, segments="model", model=tmp_path)
    assert learned.sequence == SEQUENCE and learned.used == 5
    assert all(action.fit_rad < 0.05 for action in learned.actions)


def test_a_model_directory_without_an_action_model_is_refused_naming_it(tmp_path, demos):
    x, _, features = _windows(demos)
    _detect_model(tmp_path, x, features)
    done = runner.invoke(app, ["lfd", "run", "--demos", str(demos), "--model", str(tmp_path)])
    assert done.exit_code == 2
    assert ACTION_FILE in done.output and "rtamp detector train" in done.output


def test_missing_demonstrations_are_refused_naming_the_command_that_records_them(tmp_path):
    done = runner.invoke(app, ["lfd", "run", "--demos", str(tmp_path / "none"), "--segments", "true"])
    assert done.exit_code == 2
    assert "rtamp detector demos" in done.output and str(tmp_path / "none") in done.output


def test_a_missing_model_is_refused_naming_the_command_that_trains_it(tmp_path, demos):
    done = runner.invoke(app, ["lfd", "run", "--demos", str(demos), "--model", str(tmp_path / "none")])
    assert done.exit_code == 2
    assert "rtamp detector train" in done.output and str(tmp_path / "none") in done.output


@pytest.mark.parametrize(
    ("option", "value"), [("--segments", "guess"), ("--verdicts", "maybe"), ("--scene", "pour")]
)
def test_a_bad_option_is_refused_naming_it(option, value):
    done = runner.invoke(app, ["lfd", "run", option, value])
    assert done.exit_code == 2
    assert option in done.output and value in done.output


def test_the_learned_plan_runs_on_its_own_stack_and_puts_the_bottle_on_the_coaster(tmp_path, demos):
    x, _, features = _windows(demos)
    version = _detect_model(tmp_path / "model", x, features)
    done = subprocess.run(
        [
            RTAMP,
            "lfd",
            "run",
            "--segments",
            "true",
            "--json",
            "--demos",
            str(demos),
            "--model",
            str(tmp_path / "model"),
            "--run-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=110,
        env={**os.environ, "COLUMNS": "200"},
        check=False,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    result = json.loads(done.stdout)
    assert result["sequence"] == SEQUENCE and [a["label"] for a in result["actions"]] == SEQUENCE
    assert result["plan"]["end"] == "finished" and result["errors"] == []
    assert result["outcome"]["bottle_on_coaster"] == 1.0 and result["success"]
    assert all(a["fit_rad"] < 0.05 for a in result["actions"])
    assert {v["label"] for v in result["verdicts"]} <= set(SEQUENCE)
    assert result["verdicts"] and all(v["available"] and v["model"] == version for v in result["verdicts"])
    assert Path(result["log"]).is_file()
