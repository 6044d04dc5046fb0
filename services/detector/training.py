"""Seeded, resumable training loops: the Action Model (supervised), the Detect Model (Reptile, then
fine-tuning per action).

A run is a function of its data, its model and training configs and their
seed: the weights start from ``torch.manual_seed(seed)``, every batch and task
is drawn from one ``numpy`` generator seeded the same way, and torch's own
random state (dropout) is forked, so training leaves the caller's random state
alone. Not so torch's CPU settings: each loop first calls
:func:`~services.detector.models.configure_cpu` with its config's ``threads``,
which sets torch's thread count and denormal flushing for the whole process and
leaves them so: a process that trains and then judges (the CLI, a test
session) runs its inference with them too, which is where they help most, and
torch has no getter for the denormal setting to restore it from. With
``save_to`` a checkpoint is written every ``save_every`` steps and at the end,
holding the optimizer and both random states; ``resume=True`` continues from it
and ends with the same weights as a run never interrupted. ``progress`` is
called after every step (:func:`rich_progress` draws a bar).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import msgspec
import numpy as np
import rich.progress
import torch
from torch import nn

from services.detector import reptile
from services.detector.checkpoint import (
    Checkpoint,
    a_kind,
    kind_of,
    load_checkpoint,
    restore,
    save_checkpoint,
)
from services.detector.config import (
    DETECT_LABELS,
    DetectModelConfig,
    FineTuneConfig,
    ModelConfig,
    ReptileConfig,
    SupervisedConfig,
)
from services.detector.errors import CheckpointError, DatasetError
from services.detector.models import (
    ActionModel,
    DetectModel,
    build_model,
    configure_cpu,
    gradient_step,
    probabilities,
)
from services.detector.windows import END, batch_index, check_labels, check_windows

__all__ = [
    "Progress",
    "ProgressFn",
    "TrainResult",
    "accuracy",
    "fine_tune_detect_model",
    "pretrain_detect_model",
    "rich_progress",
    "train_supervised",
]

RESUME_IGNORES = ("save_every", "threads")
"""Training-config fields a resumed run may change: they do not change the weights it ends with."""


class Progress(NamedTuple):
    """After a step: which loop (``supervised``, ``reptile``), steps done of ``total``, that step's loss."""

    stage: str
    step: int
    total: int
    loss: float


ProgressFn = Callable[[Progress], None]


class TrainResult(NamedTuple):
    """The trained model (eval mode), its checkpoint (as saved, if saved), and the losses of this call."""

    model: ActionModel | DetectModel
    checkpoint: Checkpoint
    losses: list[float]


def _judged(
    model: ActionModel | DetectModel, x: np.ndarray, y: np.ndarray, limit: int
) -> tuple[np.ndarray, np.ndarray]:
    """The model's probabilities on at most ``limit`` evenly spread windows of ``x``, and their labels."""
    index = np.unique(np.linspace(0, len(x) - 1, min(limit, len(x))).astype(int))
    return probabilities(model, x[index]), y[index]


def accuracy(model: ActionModel | DetectModel, x: np.ndarray, y: np.ndarray, limit: int = 512) -> float:
    """Fraction of windows whose most probable label is ``y``, on at most ``limit`` evenly spread windows."""
    p, y = _judged(model, x, y, limit)
    return float((p.argmax(axis=1) == y).mean())


def _fit_metrics(model: DetectModel, x: np.ndarray, y: np.ndarray, limit: int = 512) -> dict[str, float]:
    """``loss`` (mean cross-entropy) and ``train_accuracy`` of the trained model, in eval mode, on at most
    ``limit`` evenly spread windows of those it was trained on."""
    p, y = _judged(model, x, y, limit)
    chosen = np.maximum(p[np.arange(len(y)), y], 1e-12)
    return {"loss": float(-np.log(chosen).mean()), "train_accuracy": float((p.argmax(axis=1) == y).mean())}


class _Run:
    """What a loop keeps between steps, and how it is saved and resumed."""

    def __init__(
        self,
        stage: str,
        model_config: ModelConfig,
        config: SupervisedConfig | ReptileConfig,
        meta: dict[str, Any],
        make_optimizer: Callable[[nn.Module], torch.optim.Optimizer],
    ) -> None:
        configure_cpu(config.threads)
        torch.manual_seed(config.seed)
        self.stage, self.config, self.meta = stage, config, meta
        self.model = build_model(model_config)
        self.optimizer = make_optimizer(self.model)
        self.rng = np.random.default_rng(config.seed)
        self.step = 0
        self.metrics: dict[str, float] = {}

    def start(self, x: torch.Tensor, save_to: Path | None, resume: bool) -> None:
        """Fresh: take the input statistics of ``x``; resumed: everything from the checkpoint."""
        if not resume:
            self.model.normalizer.fit(x)
        elif save_to is None:
            raise CheckpointError("resume needs save_to: the checkpoint to continue from")
        else:
            self.resume_from(save_to)

    def resume_from(self, path: Path) -> None:
        """Take weights, optimizer, random states and step from the checkpoint at ``path``."""
        if not path.exists():
            raise CheckpointError(f"{path}: no checkpoint to resume from (train without resume first)")
        found = load_checkpoint(path, kind=kind_of(self.model.config), model=self.model.config, **self.meta)
        if found.resume is None:
            raise CheckpointError(f"{path} holds no training state to resume from (a fine-tuned model?)")
        ours = self._training()
        theirs = found.training
        diffs = [
            f"{k} {theirs.get(k)!r} in the checkpoint, {ours[k]!r} now"
            for k in ours
            if k not in RESUME_IGNORES and theirs.get(k) != ours[k]
        ]
        if diffs:
            raise CheckpointError(f"{path}: cannot resume with another training config: " + ", ".join(diffs))
        restore(found, self.model, path)
        self.optimizer.load_state_dict(found.resume["optimizer"])
        torch.set_rng_state(found.resume["torch_rng"])
        self.rng.bit_generator.state = found.resume["numpy_rng"]
        self.step, self.metrics = found.step, dict(found.metrics)

    def _training(self) -> dict[str, Any]:
        return {"stage": self.stage, **msgspec.to_builtins(self.config)}

    def checkpoint(self) -> Checkpoint:
        return Checkpoint(
            model=self.model.config,
            state_dict={k: v.clone() for k, v in self.model.state_dict().items()},
            training=self._training(),
            metrics=dict(self.metrics),
            step=self.step,
            resume={
                "optimizer": self.optimizer.state_dict(),
                "torch_rng": torch.get_rng_state(),
                "numpy_rng": self.rng.bit_generator.state,
            },
            **{k: tuple(v) for k, v in self.meta.items()},
        )

    def loop(
        self,
        total: int,
        one_step: Callable[[], float],
        save_to: Path | None,
        progress: ProgressFn | None,
    ) -> tuple[Checkpoint, list[float]]:
        """Run steps until ``total``, saving every ``save_every``; (final checkpoint unsaved, losses)."""
        losses: list[float] = []
        self.model.train()
        while self.step < total:
            losses.append(one_step())
            self.step += 1
            self.metrics = {"loss": float(np.mean(losses[-20:]))}
            if save_to is not None and self.step % self.config.save_every == 0 and self.step < total:
                save_checkpoint(save_to, self.checkpoint())
            if progress is not None:
                progress(Progress(self.stage, self.step, total, losses[-1]))
        self.model.eval()
        return self.checkpoint(), losses


def _finish(run: _Run, checkpoint: Checkpoint, save_to: Path | None, losses: list[float]) -> TrainResult:
    if save_to is not None:
        checkpoint = save_checkpoint(save_to, checkpoint)
    return TrainResult(run.model, checkpoint, losses)


def train_supervised(
    model_config: ModelConfig,
    x: np.ndarray,
    y: np.ndarray,
    config: SupervisedConfig,
    *,
    features: list[str],
    labels: list[str],
    save_to: str | Path | None = None,
    resume: bool = False,
    progress: ProgressFn | None = None,
    action: str = "",
) -> TrainResult:
    """Train a model (the Action Model, or a Detect Model from scratch) on windows ``x`` with labels ``y``.

    ``x`` (N, window, F) float32, ``y`` (N,) int in [0, n_labels); ``features``
    and ``labels`` name the F inputs and the outputs and go into the checkpoint, and ``action`` the
    label a Detect Model judges.
    Each step draws a batch (:func:`~.windows.batch_index`: ``batch_size`` windows, or
    ``config.balanced`` as many of each class) and takes one Adam step of cross-entropy on the logits.
    """
    x = check_windows(x, window=model_config.window, n_features=model_config.n_features)
    y = check_labels(y, len(x), model_config.n_labels)
    if len(x) < 2:
        raise DatasetError("supervised training needs at least 2 windows (batch norm needs a batch)")
    save_to = None if save_to is None else Path(save_to)
    with torch.random.fork_rng():
        run = _Run(
            "supervised",
            model_config,
            config,
            {"features": features, "labels": labels},
            lambda m: torch.optim.Adam(m.parameters(), lr=config.lr),
        )
        xs, ys = torch.from_numpy(x), torch.from_numpy(y)
        run.start(xs, save_to, resume)

        def one_step() -> float:
            index = torch.from_numpy(batch_index(run.rng, y, config.batch_size, config.balanced))
            return gradient_step(run.model, run.optimizer, xs[index], ys[index])

        checkpoint, losses = run.loop(config.steps, one_step, save_to, progress)
    run.metrics["train_accuracy"] = accuracy(run.model, x, y)
    final = dataclasses.replace(checkpoint, metrics=dict(run.metrics), action=action)
    return _finish(run, final, save_to, losses)


def _check_groups(action: np.ndarray, phase: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Action and phase labels, one per window of ``n``: the task sampler sees the labels, not the windows."""
    action = np.asarray(action)
    n_actions = int(action.max(initial=0)) + 1 if np.issubdtype(action.dtype, np.integer) else 1
    return check_labels(action, n, n_actions, "action"), check_labels(phase, n, END + 1, "phase")


def pretrain_detect_model(
    model_config: DetectModelConfig,
    x: np.ndarray,
    action: np.ndarray,
    phase: np.ndarray,
    config: ReptileConfig,
    *,
    features: list[str],
    ends: np.ndarray | None = None,
    save_to: str | Path | None = None,
    resume: bool = False,
    progress: ProgressFn | None = None,
) -> TrainResult:
    """Pre-train a Detect Model with Reptile on windows ``x`` labelled by ``action`` and ``phase`` (N,).

    Tasks pair two (action, phase) groups, or (a share ``config.outcome_tasks``) one action's successful
    and failed execution ends, which ``ends`` marks (:class:`reptile.TaskSampler`); each iteration runs
    the inner loop from the current weights and takes the outer step with eps annealed over
    ``iterations``. Without ``ends`` the seed's tasks alone are drawn (the checkpoint records
    ``outcome_tasks`` 0).
    """
    x = check_windows(x, window=model_config.window, n_features=model_config.n_features)
    action, phase = _check_groups(action, phase, len(x))
    if ends is None:  # no end windows: the seed's tasks alone, and the checkpoint says so
        config = msgspec.structs.replace(config, outcome_tasks=0.0)
    sampler = reptile.TaskSampler(action, phase, ends, config.outcome_tasks)
    save_to = None if save_to is None else Path(save_to)
    with torch.random.fork_rng():
        run = _Run(
            "reptile",
            model_config,
            config,
            {"features": features, "labels": list(DETECT_LABELS)},
            lambda m: reptile.inner_optimizer(m, config.inner_lr),
        )
        xs = torch.from_numpy(x)
        run.start(xs, save_to, resume)

        def one_step() -> float:
            theta = reptile.snapshot(run.model)
            task = sampler.sample(run.rng)
            loss = reptile.inner_loop(
                run.model, run.optimizer, xs, task, run.rng, steps=config.inner_steps, shots=config.shots
            )
            eps = reptile.anneal(run.step, config.iterations, config.outer_step, config.outer_step_final)
            reptile.outer_update(run.model, theta, eps)
            return loss

        checkpoint, losses = run.loop(config.iterations, one_step, save_to, progress)
    return _finish(run, checkpoint, save_to, losses)


def fine_tune_detect_model(
    pretrained: Checkpoint,
    x: np.ndarray,
    labels: np.ndarray,
    config: FineTuneConfig,
    *,
    action: str,
    save_to: str | Path | None = None,
) -> TrainResult:
    """The pre-trained Detect Model fine-tuned to judge ``action`` (binary ``labels``, see
    :func:`reptile.fine_tune_labels`); its checkpoint names the action and the pre-training's version.

    The checkpoint's ``step`` is the pre-training's plus the fine-tuning steps,
    so its version (``detect@<step>-<digest>``) differs from the pre-trained
    one's in its step, not only in the digest. Its ``loss`` metric is the
    fine-tuned model's cross-entropy on the fine-tuning windows (eval mode,
    after the last step, on at most 512 of them evenly spread; the returned
    ``losses`` are each step's, before it), beside ``train_accuracy`` on the
    same windows.
    """
    if pretrained.kind != "detect":
        raise CheckpointError(f"fine-tuning needs a pre-trained detect model; got {a_kind(pretrained.kind)}")
    configure_cpu(config.threads)
    base = build_model(pretrained.model)
    restore(pretrained, base)
    tuned, losses = reptile.fine_tune(base, x, labels, config)
    y = check_labels(labels, len(x), 2)
    checkpoint = Checkpoint(
        model=pretrained.model,
        features=pretrained.features,
        labels=pretrained.labels,
        state_dict={k: v.clone() for k, v in tuned.state_dict().items()},
        training={"stage": "fine_tune", "pretrained": pretrained.version, **msgspec.to_builtins(config)},
        metrics=_fit_metrics(tuned, np.asarray(x, dtype=np.float32), y),
        step=pretrained.step + len(losses),
        action=action,
    )
    if save_to is not None:
        checkpoint = save_checkpoint(save_to, checkpoint)
    return TrainResult(tuned, checkpoint, losses)


@contextmanager
def rich_progress(description: str) -> Iterator[ProgressFn]:
    """A progress bar on the terminal for one loop: steps done, total, the last loss."""
    columns = (*rich.progress.Progress.get_default_columns(), rich.progress.TextColumn("{task.fields[loss]}"))
    with rich.progress.Progress(*columns) as bar:
        task = bar.add_task(description, total=None, loss="")

        def update(p: Progress) -> None:
            bar.update(task, completed=p.step, total=p.total, loss=f"loss {p.loss:.4f}")

        yield update
