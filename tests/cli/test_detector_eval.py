"""``rtamp detector eval`` end to end on a tiny model: held-out data collected with another seed, every
method scored per label, refusals that name what to do; and data from before the RT monitors ran."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from cli.detector.collect.collector import collect
from cli.detector.collect.config import CollectConfig, DemoConfig
from cli.detector.collect.demos import record_demos
from cli.detector.collect.store import load_dataset, load_demos
from cli.detector.evaluate.benchmark import METHODS, check_held_out, rt_verdicts, targets, training_data
from cli.main import app
from services.detector.config import (
    ActionModelConfig,
    DetectModelConfig,
    FineTuneConfig,
    Preset,
    ReptileConfig,
    SupervisedConfig,
)
from services.detector.errors import DatasetError
from services.detector.inputs import detect_names
from services.detector.pipeline import train_bundle
from services.planner.hybrid import HybridPlanner

TRAIN_SEED, TEST_SEED = 5, 7
WINDOW = 40
TINY = Preset(
    name="tiny",
    downsample=4,
    window_stride=20,
    action=SupervisedConfig(steps=5, batch_size=8),
    reptile=ReptileConfig(iterations=5, shots=2),
    fine_tune=FineTuneConfig(steps=2),
    fine_tune_executions=FineTuneConfig(steps=2, batch_size=16),
)
runner = CliRunner()


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny model trained on 3 faulted episodes (seed 5) and 1 demonstration: its directory, demos dir."""
    root = tmp_path_factory.mktemp("eval")
    data_dir, demos_dir, model = root / "random", root / "demos", root / "model"
    data_dir.mkdir()
    demos_dir.mkdir()
    hybrid = HybridPlanner("openarm")
    collect(CollectConfig(episodes=3, seed=TRAIN_SEED, failure_rate=1.0), data_dir, planner=hybrid)
    record_demos(DemoConfig(n=1, seed=0), demos_dir, planner=hybrid)
    data = load_dataset(data_dir)
    n_features, n_labels = len(data.feature_names), len(data.label_names)
    train_bundle(
        data,
        load_demos(demos_dir),
        model,
        TINY,
        action_config=ActionModelConfig(
            n_features=n_features, n_labels=n_labels, window=WINDOW, downsample=4, hidden=8, fc=(8, 8)
        ),
        detect_config=DetectModelConfig(
            n_features=len(detect_names(data.feature_names)),
            window=WINDOW,
            downsample=4,
            d_model=16,
            heads=4,
            feedforward=16,
            layers=1,
        ),
        demos_path=demos_dir,
    )
    return model, demos_dir


def _eval(model, test, demos, *more: str):
    args = ["detector", "eval", "--model", str(model), "--test-data", str(test), "--demos", str(demos)]
    return runner.invoke(app, [*args, "--lfd-trials", "0", *more])


def test_it_scores_every_method_on_every_label_of_held_out_data(trained, tmp_path):
    model, demos = trained
    test = tmp_path / "test"
    done = _eval(model, test, demos, "--episodes", "2", "--seed", str(TEST_SEED), "--json")
    assert done.exit_code == 0, done.output
    result = json.loads(done.stdout)
    assert result == json.loads((model / "eval.json").read_text())
    data = load_dataset(test)
    assert data.manifest["config"]["seed"] == TEST_SEED and result["data"]["test"]["episodes"] == 2
    labels = sorted({data.label_names[i] for i in data.executions.label})
    assert set(result["f1"]) == set(METHODS) == set(result["metrics"])
    for method in METHODS:
        assert sorted(result["f1"][method]) == labels
        for label in labels:
            row = result["metrics"][method][label]
            if "not_measured" in row:
                assert method not in ("pretrained", "rt_monitors") and row["not_measured"]
                continue
            assert row["n"] == int((data.executions.label == data.label_names.index(label)).sum())
            assert all(row[k] is None or 0.0 <= row[k] <= 1.0 for k in ("accuracy", "f1", "auroc"))
    rt = result["metrics"]["rt_monitors"]["all"]
    assert rt["n"] == len(data.executions) and rt["failures"] == int((~data.executions.success).sum())
    assert result["inference_ms"] > 0 and result["targets"][-1]["target"].startswith("inference")
    assert "accuracy" in result["segmentation"] and "not_measured" in result["lfd"]
    assert set(result["model"]["versions"]) >= {"detect.pt", "action.pt"}


def test_a_missing_model_directory_is_refused_naming_the_train_command(tmp_path):
    done = _eval(tmp_path / "none", tmp_path / "test", tmp_path / "demos")
    assert done.exit_code == 2
    assert "rtamp detector train" in done.output and not (tmp_path / "test").exists()


def test_held_out_data_of_the_training_seed_is_refused(trained, tmp_path):
    model, demos = trained
    done = _eval(model, tmp_path / "test", demos, "--seed", str(TRAIN_SEED))
    assert done.exit_code == 2
    assert f"seed {TRAIN_SEED}" in done.output and "another seed" in done.output
    assert not (tmp_path / "test").exists()


def test_a_model_json_naming_one_training_dataset_still_names_its_data_and_seed():
    """model.json from before training took several --data: ``random.path`` and ``random.seed``."""
    info = {"data": {"random": {"path": "runs/a", "seed": 3, "episodes": 5}}}
    assert training_data(info) == {"paths": ["runs/a"], "seeds": [3], "episodes": 5}
    with pytest.raises(DatasetError, match="has seed 3, a seed of the data the model was trained on"):
        check_held_out(info, 3, "--seed")
    check_held_out(info, 4, "--seed")
    assert info["data"]["random"]["path"] == "runs/a", "model.json's info is read, not changed"


def test_data_collected_before_the_rt_monitors_loads_and_rt_monitors_is_refused(trained, tmp_path):
    """A shard without exec_rt/exec_rts (the collector before this change) still loads."""
    source = load_dataset(trained[0].parent / "random")
    (tmp_path / "manifest.json").write_text((source.path / "manifest.json").read_text())
    for shard in source.manifest["shards"]:
        with np.load(source.path / shard["file"]) as npz:
            arrays = {k: npz[k] for k in npz.files if k not in ("exec_rt", "exec_rts")}
        np.savez_compressed(tmp_path / shard["file"], **arrays)
    old = load_dataset(tmp_path)
    assert old.executions.rt is None and old.executions.rts is None
    assert np.array_equal(old.executions.success, source.executions.success)
    with pytest.raises(DatasetError, match="has no exec_rt array"):
        rt_verdicts(old)
    fresh = rt_verdicts(dataclasses.replace(old, executions=source.executions))
    assert np.array_equal(fresh.p_failure > 0.5, source.executions.rt)


def test_the_targets_judge_both_fine_tuned_methods_on_every_action():
    def rows(**f1):
        return {label: {"f1": v} if v is not None else {"not_measured": "no file"} for label, v in f1.items()}

    metrics = {
        "finetuned": rows(pick=0.95, pour=None, pull=1.0),
        "finetuned_executions": rows(pick=0.85, pour=0.97, pull=0.95),
        "baseline": rows(pick=0.9, pour=0.99, pull=1.0),
    }
    status = {t["target"]: t["status"] for t in targets(metrics, ["pick", "pour", "pull"], 0.5)}
    demos, executions = "finetuned (fine-tuned from the demonstrations)", "finetuned_executions ("
    assert status[f"{demos} F1 >= 0.9 on pick"] == "PASS"
    assert status[f"{demos} F1 above the baseline's on pick"] == "PASS"
    assert status[f"{demos} F1 >= 0.9 on pour"] == "not measured"
    by_executions = {k: v for k, v in status.items() if k.startswith(executions)}
    assert list(by_executions.values()) == ["FAIL", "FAIL", "PASS", "FAIL", "PASS", "FAIL"]
    assert status[f"{demos} F1 above the baseline's on pull"] == "PASS"  # both 1: nothing is above
    detail = {t["target"]: t["detail"] for t in targets(metrics, ["pull"], 0.5)}
    assert detail[f"{demos} F1 above the baseline's on pull"] == "both 1.000: tied at the ceiling"
    assert status["inference <= 2.0 ms per window"] == "PASS" and len(status) == 13
