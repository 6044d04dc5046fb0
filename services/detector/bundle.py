"""A trained detector on disk: one directory of checkpoints, what ``rtamp detector train`` writes and the
service, ``rtamp detector eval`` and ``rtamp lfd run`` read.

=================================  ==================================================================
file                               holds
=================================  ==================================================================
``action.pt``                      the Action Model (segments demonstrations; labels = the label map's)
``detect.pt``                      the Detect Model pre-trained with Reptile (judges any action)
``detect-<label>.pt``              it fine-tuned to ``<label>`` from the demonstrations (the seed's way)
``detect-<label>-executions.pt``   it fine-tuned to ``<label>`` from success/failure-labelled executions
``scratch-<label>.pt``             the same architecture trained from scratch on the same data as above
``model.json``                     what made them: preset, seed, data, versions, metrics (written last)
``run.json``                       the data the training run trains on (written first: a resume checks it)
=================================  ==================================================================

Only ``detect.pt`` is required: a label without a fine-tuned model is judged by the pre-trained one. A
directory is one training run, so every checkpoint in it must read the same state vector: the Action
Model as it is, the Detect Models with their execution's inputs after it (:mod:`.inputs`).
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

from services.detector.checkpoint import Checkpoint, load_checkpoint, load_model, names_differ
from services.detector.errors import CheckpointError
from services.detector.inputs import FROM_START, state_names
from services.detector.models import ActionModel, DetectModel
from services.detector.paths import DEFAULT_SOURCE, MODEL_DIR, PRETRAINED_FILE, Source

__all__ = [
    "ACTION_FILE",
    "DEFAULT_SOURCE",
    "MANIFEST",
    "MODEL_DIR",
    "PRETRAINED_FILE",
    "Bundle",
    "Source",
    "load_bundle",
    "model_file",
    "read_bundle_manifest",
    "write_bundle_manifest",
]

ACTION_FILE = "action.pt"
MANIFEST = "model.json"
FORMAT = "rtamp-detector-model"
_NAMES: dict[Source, str] = {
    "demos": "detect-{label}.pt",
    "executions": "detect-{label}-executions.pt",
    "scratch": "scratch-{label}.pt",
}
_PATTERNS: dict[Source, re.Pattern[str]] = {
    source: re.compile(re.escape(name).replace(re.escape("{label}"), r"(?P<label>[a-z_]+)"))
    for source, name in _NAMES.items()
}


def model_file(label: str, source: Source = "demos") -> str:
    """The file name of the model judging ``label`` trained from ``source``."""
    return _NAMES[source].format(label=label)


@dataclasses.dataclass(frozen=True)
class Bundle:
    """The models of one model directory, in eval mode, with their checkpoints (for versions and metrics)."""

    path: Path
    pretrained: DetectModel
    checkpoints: dict[str, Checkpoint]
    tuned: dict[Source, dict[str, DetectModel]]
    features: tuple[str, ...]
    """The state vector its models read (the Detect Models more after it: :mod:`.inputs`)."""
    action: ActionModel | None = None

    def tuned_labels(self, source: Source) -> list[str]:
        """The labels with a model fine-tuned from ``source`` (the others are judged by ``detect.pt``)."""
        return sorted(self.tuned[source])

    def segmenter(self) -> tuple[ActionModel, tuple[str, ...]]:
        """The Action Model and its label names (by output index), or an error naming the missing file."""
        if self.action is None:
            raise CheckpointError(
                f"{self.path}: no {ACTION_FILE} (the Action Model); run `rtamp detector train`"
            )
        return self.action, self.checkpoints[ACTION_FILE].labels

    def judge(self, label: str, source: Source) -> tuple[DetectModel, str]:
        """The model judging ``label`` (the fine-tuned one from ``source``, else the pre-trained one) and
        its version."""
        model = self.tuned[source].get(label)
        if model is None:
            return self.pretrained, self.checkpoints[PRETRAINED_FILE].version
        return model, self.checkpoints[model_file(label, source)].version


def _expect(features: tuple[str, ...] | None, kind: str, **more: Any) -> dict[str, Any]:
    return {"kind": kind, **({} if features is None else {"features": features}), **more}


def load_bundle(
    path: str | Path,
    *,
    features: tuple[str, ...] | list[str] | None = None,
    labels: tuple[str, ...] | None = None,
) -> Bundle:
    """The models in directory ``path``; the state vector ``features`` (names, in order) and the Action
    Model's ``labels`` are checked when given. A missing directory or ``detect.pt``, or a checkpoint that
    does not fit, is an error naming the file and what differs."""
    path = Path(path)
    if not (path / PRETRAINED_FILE).is_file():
        found = "no such directory" if not path.is_dir() else f"no {PRETRAINED_FILE} in it"
        raise CheckpointError(f"{path}: not a detector model directory ({found}; run `rtamp detector train`)")
    pretrained, first = load_model(path / PRETRAINED_FILE, kind="detect")
    state = state_names(first.features)
    if state is None:
        raise CheckpointError(
            f"{path / PRETRAINED_FILE} does not read its execution's {', '.join(FROM_START)} after the "
            "state vector (trained before the Detect Model took them); train its models again "
            f"(`rtamp detector train --force --out {path}` replaces them)"
        )
    if features is not None and state != tuple(features):
        raise CheckpointError(
            f"{path / PRETRAINED_FILE} does not fit: " + names_differ("features", state, tuple(features))
        )
    checkpoints = {PRETRAINED_FILE: first}
    tuned: dict[Source, dict[str, DetectModel]] = {source: {} for source in _PATTERNS}
    for file in sorted(path.glob("*.pt")):
        for source, pattern in _PATTERNS.items():
            match = pattern.fullmatch(file.name)
            if match:
                model, checkpoint = load_model(file, **_expect(first.features, "detect"))
                if checkpoint.action and checkpoint.action != match["label"]:
                    raise CheckpointError(
                        f"{file} judges {checkpoint.action!r}, its name says {match['label']!r}"
                    )
                tuned[source][match["label"]] = model
                checkpoints[file.name] = checkpoint
    action = None
    if (path / ACTION_FILE).is_file():
        expect = _expect(state, "action", **({} if labels is None else {"labels": labels}))
        action, checkpoints[ACTION_FILE] = load_model(path / ACTION_FILE, **expect)
    return Bundle(path, pretrained, checkpoints, tuned, state, action)


def write_bundle_manifest(path: str | Path, info: dict[str, Any]) -> Path:
    """Write ``model.json`` (atomically) with ``info`` beside the format and every checkpoint's version."""
    path = Path(path)
    versions = {file.name: load_checkpoint(file).version for file in sorted(path.glob("*.pt"))}
    data = {"format": FORMAT, "versions": versions, **info}
    partial = path / (MANIFEST + ".partial")
    partial.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    return partial.replace(path / MANIFEST)


def read_bundle_manifest(path: str | Path) -> dict[str, Any]:
    """``model.json`` of directory ``path``, or an error naming what is missing or unreadable."""
    file = Path(path) / MANIFEST
    try:
        data = json.loads(file.read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{file}: missing (an unfinished training run?)") from None
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{file}: not JSON ({err})") from None
    if data.get("format") != FORMAT:
        raise CheckpointError(f"{file}: format {data.get('format')!r}, expected {FORMAT!r}")
    return data
