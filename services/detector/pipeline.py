"""One training run, data to model directory: what ``rtamp detector train`` does (issue 8, the second seed).

The stages, in order, each into its file of the model directory (:mod:`.bundle`):

1. the Action Model on sliding windows of the random executions (``action.pt``);
2. the Detect Model pre-trained with Reptile on every execution's (label, phase) windows and, as outcome
   tasks, the windows at its end, labelled with its success (``detect.pt``);
3. the demonstrations segmented by the Action Model, and per label found the pre-trained model fine-tuned
   on its segments, end phase 1 (``detect-<label>.pt``; the seed's way);
4. per label, it fine-tuned on the executions' end windows, 1 where it succeeded, in class-balanced
   batches (``detect-<label>-executions.pt``);
5. per label, the same architecture trained from scratch on the same windows and labels as 4, in
   balanced batches too, for the preset's ``scratch`` steps (``scratch-<label>.pt``: what Reptile adds,
   for evaluation);
6. ``model.json``, last: preset, seed, data, model configs, per-file metrics, segmentation accuracy,
   wall time per stage.

The Action Model reads the state vectors; every Detect Model window (2 to 5) each sample's state
vector and its execution inputs (:mod:`.inputs`), a demonstration's segment taken as an execution.

``resume`` continues ``action.pt``, ``detect.pt`` and each ``scratch-<label>.pt`` from their checkpoints
(a finished one is kept as it is); the fine-tunings (seconds) run again and give the same weights. A
run writes what it trains on to ``run.json`` when it starts, and a resume on other data is refused (the
checkpoints refuse another preset or seed themselves); a directory from before ``run.json`` resumes on
whatever data it is given.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from services.detector.bundle import (
    ACTION_FILE,
    MANIFEST,
    PRETRAINED_FILE,
    Source,
    model_file,
    read_bundle_manifest,
    write_bundle_manifest,
)
from services.detector.config import (
    DETECT_LABELS,
    ActionModelConfig,
    DetectModelConfig,
    Preset,
)
from services.detector.config import preset as named_preset
from services.detector.errors import DatasetError, DetectorError
from services.detector.examples import (
    DemoData,
    EndWindows,
    ExecutionWindows,
    RandomData,
    action_windows,
    demo_examples,
    execution_end_windows,
    execution_windows,
)
from services.detector.features import features_for
from services.detector.inputs import FROM_START, detect_names
from services.detector.labels import IDLE
from services.detector.reptile import NOT_AN_END
from services.detector.training import (
    Progress,
    TrainResult,
    fine_tune_detect_model,
    pretrain_detect_model,
    train_supervised,
)
from services.detector.windows import END

__all__ = ["STAGES", "StageProgress", "check_inputs", "prepare_model_dir", "train_bundle"]

RUN_FILE = "run.json"
"""The data a model directory's run trains on, written when it starts."""

STAGES = ("action", "reptile", "demos", "executions", "scratch")
"""The stages' names, as progress reports and ``model.json``'s timing give them."""

Examples = dict[str, tuple[np.ndarray, np.ndarray]]
"""Per label name: its windows (N, T, F) and binary labels (N,)."""

StageProgress = Callable[[Progress], None]
"""Hears after every step of a stage: ``Progress(stage, done, total, loss)`` with ``stage`` of
:data:`STAGES`; a stage of several models (the fine-tunings, scratch) counts over all of them."""


def prepare_model_dir(out: str | Path, *, resume: bool = False, force: bool = False) -> Path:
    """``out`` ready for a run: made if missing; one holding files is refused unless ``resume`` continues
    it or ``force`` replaces it (only a model directory: one with ``.pt`` files or ``model.json``)."""
    out = Path(out)
    if resume and force:
        raise DetectorError("--resume continues a run and --force replaces it: choose one")
    if out.exists() and not out.is_dir():
        raise DetectorError(f"{out} is a file, not a model directory")
    if out.is_dir() and any(out.iterdir()) and not resume:
        if not force:
            raise DetectorError(
                f"{out} is not empty; choose another --out, --resume to continue it or --force to replace it"
            )
        if not any((out / name).is_file() for name in (MANIFEST, RUN_FILE)) and not any(out.glob("*.pt")):
            raise DetectorError(
                f"{out} holds no .pt files, {MANIFEST} nor {RUN_FILE}: not a model directory, "
                "so --force leaves it alone"
            )
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


class _Clock:
    """Wall seconds per stage, and the stage's progress callback."""

    def __init__(self, progress: StageProgress | None) -> None:
        self.progress = progress
        self.seconds: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        started = time.monotonic()
        yield
        self.seconds[f"{name}_s"] = round(time.monotonic() - started, 1)

    def reporter(self, name: str, done: int = 0, total: int | None = None) -> StageProgress | None:
        """A loop's progress as stage ``name``'s, offset by ``done`` steps of ``total`` (several models)."""
        if self.progress is None:
            return None
        report = self.progress
        return lambda p: report(Progress(name, done + p.step, total or p.total, p.loss))


def _file_entry(result: TrainResult, x: np.ndarray, y: np.ndarray | None = None) -> dict[str, Any]:
    """What ``model.json`` says of one file: its metrics, its windows and (a Detect Model's) positives."""
    entry: dict[str, Any] = {"metrics": result.checkpoint.metrics, "windows": len(x)}
    if y is not None:
        entry["positives"] = int(y.sum())
    return entry


@dataclasses.dataclass
class _Run:
    """One training run's inputs and what it has written so far (``files``: ``model.json``'s entries)."""

    out: Path
    preset: Preset
    seed: int
    resume: bool
    features: list[str]
    labels: list[str]
    clock: _Clock
    files: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)

    @property
    def detect_features(self) -> list[str]:
        """What the Detect Models read (:mod:`.inputs`): the state vector and its object since the start."""
        return list(detect_names(self.features))

    def continues(self, file: str) -> bool:
        """Whether ``file``'s loop goes on from its checkpoint (resuming, and it is there)."""
        return self.resume and (self.out / file).is_file()

    def seeded(self, config: Any) -> Any:
        """A training config of the preset with the run's seed."""
        return msgspec.structs.replace(config, seed=self.seed)


def _train_action(run: _Run, data: RandomData, config: ActionModelConfig) -> TrainResult:
    x, y = action_windows(data, config.window, run.preset.window_stride)
    result = train_supervised(
        config,
        x,
        y,
        run.seeded(run.preset.action),
        features=run.features,
        labels=run.labels,
        save_to=run.out / ACTION_FILE,
        resume=run.continues(ACTION_FILE),
        progress=run.clock.reporter("action"),
    )
    run.files[ACTION_FILE] = _file_entry(result, x)
    return result


def _pretrain(
    run: _Run, windows: ExecutionWindows, ends: EndWindows, config: DetectModelConfig
) -> TrainResult:
    """Reptile on the executions' phase windows (the seed's tasks) and their end windows (outcome tasks)."""
    x = np.concatenate([windows.x, ends.x])
    result = pretrain_detect_model(
        config,
        x,
        np.concatenate([windows.label, ends.label]),
        np.concatenate([windows.phase, np.full(len(ends.x), END)]),
        run.seeded(run.preset.reptile),
        features=run.detect_features,
        ends=np.concatenate([np.full(len(windows.x), NOT_AN_END), ends.success.astype(np.int64)]),
        save_to=run.out / PRETRAINED_FILE,
        resume=run.continues(PRETRAINED_FILE),
        progress=run.clock.reporter("reptile"),
    )
    run.files[PRETRAINED_FILE] = _file_entry(result, x)
    return result


def _fine_tune(run: _Run, stage: Source, detect: TrainResult, examples: Examples) -> None:
    """Per label, the pre-trained model fine-tuned on its examples, into ``model_file(label, stage)``."""
    for k, (label, (x, y)) in enumerate(examples.items()):
        file = model_file(label, stage)
        config = run.preset.fine_tune if stage == "demos" else run.preset.fine_tune_executions
        tuned = fine_tune_detect_model(
            detect.checkpoint, x, y, run.seeded(config), action=label, save_to=run.out / file
        )
        run.files[file] = _file_entry(tuned, x, y)
        if run.clock.progress is not None:
            run.clock.progress(Progress(stage, k + 1, len(examples), tuned.checkpoint.metrics["loss"]))


def _scratch(run: _Run, config: DetectModelConfig, examples: Examples) -> None:
    """Per label, a Detect Model trained from random weights on its examples (the preset's ``scratch``
    counts, class-balanced batches like the fine-tuning's); its checkpoint names the label it judges."""
    steps = run.preset.scratch.steps
    for k, (label, (x, y)) in enumerate(examples.items()):
        file = model_file(label, "scratch")
        result = train_supervised(
            config,
            x,
            y,
            run.seeded(run.preset.scratch),
            features=run.detect_features,
            labels=list(DETECT_LABELS),
            save_to=run.out / file,
            resume=run.continues(file),
            progress=run.clock.reporter("scratch", k * steps, len(examples) * steps),
            action=label,
        )
        run.files[file] = _file_entry(result, x, y)


def _by_label(run: _Run, ends: EndWindows) -> Examples:
    """The executions' fine-tuning examples (end windows, 1 where it succeeded) of every label but idle
    with at least two windows."""
    return {
        name: ends.of_label(i)
        for i, name in enumerate(run.labels)
        if name != IDLE and (ends.label == i).sum() >= 2
    }


def check_inputs(data: RandomData, demos: DemoData) -> None:
    """Refuse what a run cannot train from, before it writes anything: demonstrations of other features
    than the dataset's, or a dataset whose robot's state vector has changed since it was collected (by
    older code: the service would refuse the models made from it)."""
    features = tuple(data.feature_names)
    if tuple(demos.manifest.get("features", features)) != features:
        raise DatasetError(
            "the demonstrations' features differ from the dataset's (collected by other code?)"
        )
    robot = data.manifest.get("robot")
    if robot and features != features_for(robot).names:
        raise DatasetError(
            f"{data.path}: its {len(features)} features are not the {len(features_for(robot))} of {robot}'s "
            "state vector, which the service judges (collected by older code): collect it again"
        )


def train_bundle(
    data: RandomData,
    demos: DemoData,
    out: str | Path,
    preset: Preset | str = "quick",
    *,
    seed: int = 0,
    resume: bool = False,
    progress: StageProgress | None = None,
    action_config: ActionModelConfig | None = None,
    detect_config: DetectModelConfig | None = None,
    demos_path: str | Path | None = None,
) -> dict[str, Any]:
    """Train every model of a detector from ``data`` (random executions) and ``demos`` into directory
    ``out`` (:func:`prepare_model_dir` it first); returns what ``model.json`` holds (with the files'
    ``versions``).

    ``preset`` (a :class:`~.config.Preset` or its name) gives the counts, every loop seeded by ``seed``;
    ``action_config`` / ``detect_config`` replace the architectures (default: the seed's sizes at the
    preset's downsampling), which a test cuts down; ``demos_path`` is where ``demos`` came from, for
    ``model.json``.
    """
    preset = named_preset(preset) if isinstance(preset, str) else preset
    check_inputs(data, demos)
    features, labels = list(data.feature_names), list(data.label_names)
    action_config = action_config or ActionModelConfig(
        n_features=len(features), n_labels=len(labels), downsample=preset.downsample
    )
    inputs = len(detect_names(features))
    detect_config = detect_config or DetectModelConfig(n_features=inputs, downsample=preset.downsample)
    if detect_config.n_features != inputs:
        raise DetectorError(
            f"the Detect Model takes {detect_config.n_features} inputs; the data's {len(features)} features "
            f"and their execution's {len(FROM_START)} (services/detector/inputs.py) are {inputs}"
        )
    if action_config.window != detect_config.window:
        raise DetectorError(
            f"the Action Model takes windows of {action_config.window} samples, "
            f"the Detect Model {detect_config.window}: they must judge the same windows"
        )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data_info = _data_info(data, demos, demos_path)
    _claim(out, data_info, resume)
    (out / MANIFEST).unlink(missing_ok=True)
    run = _Run(out, preset, seed, resume, features, labels, _Clock(progress))
    window, stride = detect_config.window, preset.window_stride
    with run.clock.stage("action"):
        action = _train_action(run, data, action_config)
    with run.clock.stage("reptile"):
        ends = execution_end_windows(data, window, count=preset.end_windows, spacing=preset.end_spacing)
        detect = _pretrain(run, execution_windows(data, window, stride), ends, detect_config)
    with run.clock.stage("demos"):
        found = demo_examples(action.model, demos, tuple(labels), window, stride, state=features)
        _fine_tune(run, "demos", detect, found.by_label)
    with run.clock.stage("executions"):
        examples = _by_label(run, ends)
        _fine_tune(run, "executions", detect, examples)
    with run.clock.stage("scratch"):
        _scratch(run, detect_config, examples)
    info = {
        "preset": msgspec.to_builtins(preset),
        "seed": seed,
        "window": window,
        "models": {
            "action": msgspec.to_builtins(action_config),
            "detect": msgspec.to_builtins(detect_config),
        },
        "features": features,
        "labels": labels,
        "data": data_info,
        "files": run.files,
        "segmentation": found.segmentation,
        "timing": {**run.clock.seconds, "total_s": round(sum(run.clock.seconds.values()), 1)},
    }
    write_bundle_manifest(out, info)
    return read_bundle_manifest(out)


_IDENTITY = {"random": ("seeds", "episodes", "samples", "executions"), "demos": ("seed", "demos", "samples")}
"""What identifies a run's data in ``run.json``: counts and seeds, not paths (one dataset has many)."""


def _claim(out: Path, data_info: dict[str, Any], resume: bool) -> None:
    """Record in ``out`` the data this run trains on; resuming, refuse data other than the run's."""
    path = out / RUN_FILE
    if resume and path.is_file():
        started = _read_claim(path)
        differs = [
            f"{kind} {key} {started.get(kind, {}).get(key)!r} then, {data_info[kind][key]!r} now"
            for kind, keys in _IDENTITY.items()
            for key in keys
            if started.get(kind, {}).get(key) != data_info[kind][key]
        ]
        if differs:
            raise DetectorError(
                f"{out} was started on other data, so --resume would mix two runs: "
                + "; ".join(differs)
                + " (pass that data, or --force to start again)"
            )
    partial = path.with_suffix(".partial")
    partial.write_text(json.dumps(data_info, indent=1))
    partial.replace(path)


def _read_claim(path: Path) -> dict[str, Any]:
    try:
        started = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise DetectorError(f"{path} is unreadable ({error}): --force to start the run again") from None
    if not isinstance(started, dict):
        raise DetectorError(f"{path} holds no run description: --force to start the run again")
    return started


def _data_info(data: RandomData, demos: DemoData, demos_path: str | Path | None) -> dict[str, Any]:
    """Where the data came from and what it was: the dataset directories, their seeds, counts."""
    return {
        "random": {
            "paths": [source["path"] for source in data.sources],
            "seeds": [source["config"].get("seed") for source in data.sources],
            "episodes": len(np.unique(data.episodes)),
            "samples": len(data.features),
            "executions": len(data.executions.label),
            "by_label": data.label_counts(),
        },
        "demos": {
            "path": None if demos_path is None else str(demos_path),
            "seed": demos.manifest.get("config", {}).get("seed"),
            "demos": len(demos.trajectories),
            "samples": sum(len(t) for t in demos.trajectories),
        },
    }
