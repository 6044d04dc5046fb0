"""Versioned checkpoints: one ``.pt`` file holding a model, what it was trained on, and how.

The file is a dict of plain values and tensors (read with ``weights_only``, so
loading a checkpoint runs no code): the format name and version, the model's
architecture (:data:`ModelConfig`, tagged with its kind), the feature names of
the state vector it reads, its output labels, the action a fine-tuned Detect
Model judges, the training config, metrics, the step it stopped at, the
weights, and (while training) what a resumed run needs. The model ``version``
names kind, step and a digest of the architecture, features, labels and
weights, so a verdict can say which weights made it.

Loading checks everything the caller states (kind, features, labels,
architecture) and names what differs; weights that do not fit the code's
architecture are refused with the keys and shapes that differ.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Any

import msgspec
import torch
from torch import nn

from services.detector.config import ActionModelConfig, ModelConfig
from services.detector.errors import CheckpointError, DetectorError
from services.detector.models import ActionModel, DetectModel, build_model

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "KEYS",
    "Checkpoint",
    "a_kind",
    "kind_of",
    "load_checkpoint",
    "load_model",
    "names_differ",
    "restore",
    "save_checkpoint",
]

FORMAT = "rtamp-detector-checkpoint"
FORMAT_VERSION = 2
"""2: a downsampling model reads its windows back from their last sample (:func:`.models.read_samples`);
version 1 read them from the first, so its weights learned other samples."""
KEYS = (
    "model",
    "features",
    "labels",
    "state_dict",
    "training",
    "metrics",
    "step",
    "action",
    "resume",
    "version",
)
"""What a file of this format version holds beside ``format`` and ``format_version``."""


def kind_of(config: ModelConfig) -> str:
    """``action`` or ``detect``: the tag the config carries."""
    return "action" if isinstance(config, ActionModelConfig) else "detect"


def a_kind(kind: str) -> str:
    """``an action model`` or ``a detect model``: the kind in an error message."""
    return f"{'an' if kind[:1] in 'aeiou' else 'a'} {kind} model"


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """What a checkpoint file holds; ``version`` is filled in by :func:`save_checkpoint`."""

    model: ModelConfig
    features: tuple[str, ...]
    labels: tuple[str, ...]
    state_dict: dict[str, torch.Tensor]
    training: dict[str, Any] = dataclasses.field(default_factory=dict)
    metrics: dict[str, float] = dataclasses.field(default_factory=dict)
    step: int = 0
    action: str = ""
    resume: dict[str, Any] | None = None
    version: str = ""

    @property
    def kind(self) -> str:
        """``action`` or ``detect``."""
        return kind_of(self.model)

    def digest(self) -> str:
        """A short hash of architecture, features, labels and weights: same digest, same judgements."""
        h = hashlib.sha256(msgspec.json.encode([self.model, self.features, self.labels, self.action]))
        for name in sorted(self.state_dict):
            h.update(name.encode())
            h.update(self.state_dict[name].detach().cpu().contiguous().numpy().tobytes())
        return h.hexdigest()[:12]


def save_checkpoint(path: str | Path, checkpoint: Checkpoint) -> Checkpoint:
    """Write ``checkpoint`` to ``path`` atomically (a crash leaves no half file); returns it versioned."""
    if len(checkpoint.features) != checkpoint.model.n_features:
        raise CheckpointError(
            f"{len(checkpoint.features)} feature names for a model of {checkpoint.model.n_features} features"
        )
    if len(checkpoint.labels) != checkpoint.model.n_labels:
        raise CheckpointError(
            f"{len(checkpoint.labels)} label names for a model of {checkpoint.model.n_labels} labels"
        )
    versioned = dataclasses.replace(
        checkpoint, version=f"{checkpoint.kind}@{checkpoint.step}-{checkpoint.digest()}"
    )
    data = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "model": msgspec.to_builtins(versioned.model),
        "features": list(versioned.features),
        "labels": list(versioned.labels),
        "state_dict": versioned.state_dict,
        "training": versioned.training,
        "metrics": versioned.metrics,
        "step": versioned.step,
        "action": versioned.action,
        "resume": versioned.resume,
        "version": versioned.version,
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    torch.save(data, partial)
    partial.replace(path)
    return versioned


def _read(path: Path) -> dict[str, Any]:
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such checkpoint") from None
    except Exception as err:
        raise CheckpointError(f"{path} is not a detector checkpoint: {err}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not a detector checkpoint (no {FORMAT!r} format marker)")
    if data.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format version {data.get('format_version')!r}; this code reads version "
            f"{FORMAT_VERSION} (retrain, or load it with the version that wrote it)"
        )
    missing = [k for k in KEYS if k not in data]
    if missing:
        raise CheckpointError(f"{path}: checkpoint lacks {missing} (a truncated or hand-made file?)")
    return data


def names_differ(what: str, found: tuple[str, ...], expected: tuple[str, ...]) -> str:
    """A sentence saying how two name lists differ: count, missing, extra, or the first reordering."""
    parts = []
    if len(found) != len(expected):
        parts.append(f"the checkpoint has {len(found)}, expected {len(expected)}")
    missing = [n for n in expected if n not in found]
    extra = [n for n in found if n not in expected]
    if missing:
        parts.append(f"missing {missing}")
    if extra:
        parts.append(f"not expected {extra}")
    if not parts:
        i = next(i for i, (a, b) in enumerate(zip(found, expected, strict=True)) if a != b)
        parts.append(f"order differs at position {i}: {found[i]!r} in the checkpoint, {expected[i]!r} wanted")
    return f"{what} differ: " + "; ".join(parts)


def _config_differs(found: ModelConfig, expected: ModelConfig) -> str:
    if kind_of(found) != kind_of(expected):
        return f"it holds {a_kind(kind_of(found))}, expected {a_kind(kind_of(expected))}"
    a, b = msgspec.structs.asdict(found), msgspec.structs.asdict(expected)
    diffs = [f"{k} {a[k]!r} in the checkpoint, {b[k]!r} expected" for k in a if a[k] != b[k]]
    return "architecture differs: " + ", ".join(diffs)


def load_checkpoint(
    path: str | Path,
    *,
    kind: str | None = None,
    features: list[str] | tuple[str, ...] | None = None,
    labels: list[str] | tuple[str, ...] | None = None,
    model: ModelConfig | None = None,
) -> Checkpoint:
    """Read the checkpoint at ``path``, refusing one that differs from what the caller states.

    ``kind`` (``action``/``detect``), ``features`` (names, in order), ``labels``
    and ``model`` (the architecture) are each checked when given; the error
    names the path and what differs.
    """
    path = Path(path)
    data = _read(path)
    try:
        config = msgspec.convert(data["model"], ModelConfig)
    except (msgspec.ValidationError, DetectorError) as err:
        raise CheckpointError(f"{path}: model architecture not understood by this code: {err}") from None
    found = Checkpoint(
        model=config,
        features=tuple(data["features"]),
        labels=tuple(data["labels"]),
        state_dict=data["state_dict"],
        training=data["training"],
        metrics=data["metrics"],
        step=data["step"],
        action=data["action"],
        resume=data["resume"],
        version=data["version"],
    )
    problems = []
    if kind is not None and found.kind != kind:
        problems.append(f"it holds {a_kind(found.kind)}, expected {a_kind(kind)}")
    if features is not None and found.features != tuple(features):
        problems.append(names_differ("features", found.features, tuple(features)))
    if labels is not None and found.labels != tuple(labels):
        problems.append(names_differ("labels", found.labels, tuple(labels)))
    if model is not None and found.model != model:
        problems.append(_config_differs(found.model, model))
    if problems:
        raise CheckpointError(f"{path} does not fit: " + "; ".join(dict.fromkeys(problems)))
    return found


def restore(checkpoint: Checkpoint, model: nn.Module, where: str | Path = "checkpoint") -> None:
    """Load the checkpoint's weights into ``model``; weights that do not fit name the keys and shapes."""
    own = model.state_dict()
    theirs = checkpoint.state_dict
    missing = sorted(set(own) - set(theirs))
    extra = sorted(set(theirs) - set(own))
    shapes = [
        f"{k} {tuple(theirs[k].shape)} in the checkpoint, {tuple(own[k].shape)} here"
        for k in sorted(set(own) & set(theirs))
        if theirs[k].shape != own[k].shape
    ]
    if missing or extra or shapes:
        parts = [f"missing {missing}"] * bool(missing) + [f"not expected {extra}"] * bool(extra) + shapes
        raise CheckpointError(
            f"{where}: weights do not fit this code's {type(model).__name__}: " + "; ".join(parts)
        )
    model.load_state_dict(theirs)


def load_model(path: str | Path, **expect: Any) -> tuple[ActionModel | DetectModel, Checkpoint]:
    """The model of the checkpoint at ``path`` in eval mode, and the checkpoint (checked as
    :func:`load_checkpoint` does, with the same keywords)."""
    checkpoint = load_checkpoint(path, **expect)
    model = build_model(checkpoint.model)
    restore(checkpoint, model, path)
    return model.eval(), checkpoint
