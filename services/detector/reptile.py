"""Reptile meta-learning (Nichol, Achiam and Schulman 2018) for the Detect Model, the way the second seed
uses it, and the few-step fine-tuning it prepares for.

Tasks are binary: the windows of every action are grouped by (action, phase)
(start, middle, end thirds of the action); a task takes two groups at random
and labels one 1, the other 0. Learning many such tasks from the same weights
is what makes a later "end of *this* action vs the rest of it" task learnable
in about 10 gradient steps from a handful of demonstrations.

One iteration: remember theta, take k inner steps on one task (reaching phi),
set theta <- theta + eps (phi - theta).
"""

from __future__ import annotations

import copy
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from services.detector.config import FineTuneConfig
from services.detector.errors import DatasetError
from services.detector.models import DetectModel, gradient_step
from services.detector.windows import END, check_labels, check_windows

__all__ = [
    "Task",
    "TaskSampler",
    "anneal",
    "fine_tune",
    "fine_tune_labels",
    "inner_loop",
    "inner_optimizer",
    "outer_update",
    "snapshot",
]


class Task(NamedTuple):
    """A binary task: the window indices of the group labelled 1 and of the group labelled 0."""

    positive: np.ndarray
    negative: np.ndarray

    def batch(self, rng: np.random.Generator, shots: int) -> tuple[np.ndarray, np.ndarray]:
        """``shots`` windows of each group (with replacement if a group is smaller): (indices, labels)."""
        pos = rng.choice(self.positive, shots, replace=len(self.positive) < shots)
        neg = rng.choice(self.negative, shots, replace=len(self.negative) < shots)
        return np.concatenate([pos, neg]), np.repeat(np.array([1, 0], dtype=np.int64), shots)


class TaskSampler:
    """Draws binary tasks from windows grouped by (action, phase); needs at least two groups."""

    def __init__(self, action: np.ndarray, phase: np.ndarray) -> None:
        action = np.asarray(action)
        phase = check_labels(phase, len(action), END + 1, "phase")
        action = check_labels(action, len(action), int(action.max(initial=0)) + 1, "action")
        keys = action * (END + 1) + phase
        self.groups = [np.flatnonzero(keys == k) for k in np.unique(keys)]
        if len(self.groups) < 2:
            raise DatasetError(
                f"Reptile needs windows of at least two (action, phase) groups; got {len(self.groups)}"
            )

    def sample(self, rng: np.random.Generator) -> Task:
        """Two different groups at random, the first labelled 1."""
        first, second = rng.choice(len(self.groups), 2, replace=False)
        return Task(self.groups[first], self.groups[second])


def inner_optimizer(model: nn.Module, lr: float) -> torch.optim.Optimizer:
    """Adam with beta1 = 0, as Nichol et al. use in Reptile's inner loop (no momentum across tasks)."""
    return torch.optim.Adam(model.parameters(), lr=lr, betas=(0.0, 0.999))


def snapshot(model: nn.Module) -> list[torch.Tensor]:
    """A copy of the model's parameters (theta, before an inner loop)."""
    return [p.detach().clone() for p in model.parameters()]


def inner_loop(
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    x: torch.Tensor,
    task: Task,
    rng: np.random.Generator,
    *,
    steps: int,
    shots: int,
) -> float:
    """``steps`` optimizer steps of cross-entropy on batches of ``task``; returns the last step's loss."""
    model.train()
    loss = 0.0
    for _ in range(steps):
        index, labels = task.batch(rng, shots)
        loss = gradient_step(model, optimizer, x[torch.from_numpy(index)], torch.from_numpy(labels))
    return loss


@torch.no_grad()
def outer_update(model: nn.Module, theta: list[torch.Tensor], eps: float) -> None:
    """Reptile's outer step in place: the model's weights (phi) become theta + eps (phi - theta)."""
    for p, t in zip(model.parameters(), theta, strict=True):
        p.copy_(t + eps * (p - t))


def anneal(iteration: int, iterations: int, start: float, final: float) -> float:
    """The outer step size at ``iteration`` of ``iterations``: linear from ``start`` to ``final``."""
    return start + (final - start) * iteration / iterations


def fine_tune_labels(phase: np.ndarray, success: np.ndarray | None = None) -> np.ndarray:
    """The seed's fine-tuning labels for one action's windows: 1 on the end phase, 0 elsewhere.

    From demonstrations alone (``success`` None) every end-phase window is a
    success. From executions labelled successful or failed (``success`` (N,)
    bool per window, from its execution), only a successful execution's end
    phase is 1: a failed execution's end looks like something the action should
    not end in.
    """
    phase = check_labels(phase, len(np.asarray(phase)), END + 1, "phase")
    end = phase == END
    if success is not None:
        success = np.asarray(success)
        if success.shape != phase.shape or success.dtype != bool:
            raise DatasetError(
                f"success must be a bool array of shape {phase.shape}; got {success.dtype} {success.shape}"
            )
        end &= success
    return end.astype(np.int64)


DEFAULT_FINE_TUNE = FineTuneConfig()


def fine_tune(
    model: DetectModel, x: np.ndarray, labels: np.ndarray, config: FineTuneConfig = DEFAULT_FINE_TUNE
) -> tuple[DetectModel, list[float]]:
    """A fine-tuned copy of pre-trained ``model`` on windows ``x`` (N, T, F) with binary ``labels`` (N,).

    The pre-trained model is left as it was, so one pre-training serves every
    action. Returns (fine-tuned model in eval mode, loss of each step).
    """
    x = check_windows(x, window=model.config.window, n_features=model.config.n_features)
    labels = check_labels(labels, len(x), 2)
    rng = np.random.default_rng(config.seed)
    tuned = copy.deepcopy(model).train()
    optimizer = inner_optimizer(tuned, config.lr)
    xs, ys = torch.from_numpy(x), torch.from_numpy(labels)
    with torch.random.fork_rng():
        torch.manual_seed(config.seed)
        batches = (_batch(xs, ys, rng, config.batch_size) for _ in range(config.steps))
        losses = [gradient_step(tuned, optimizer, bx, by) for bx, by in batches]
    return tuned.eval(), losses


def _batch(
    xs: torch.Tensor, ys: torch.Tensor, rng: np.random.Generator, batch_size: int
) -> tuple[torch.Tensor, torch.Tensor]:
    if 0 < batch_size < len(ys):
        index = torch.from_numpy(rng.choice(len(ys), batch_size, replace=False))
        return xs[index], ys[index]
    return xs, ys
