"""Reptile meta-learning (Nichol, Achiam and Schulman 2018) for the Detect Model, the way the second seed
uses it, and the few-step fine-tuning it prepares for.

Tasks are binary. The seed's: the windows of every action are grouped by
(action, phase) (start, middle, end thirds of the action); a task takes two
groups at random and labels one 1, the other 0. Learning many such tasks from
the same weights is what makes a later "end of *this* action vs the rest of it"
task learnable in about 10 gradient steps from a handful of demonstrations.

Ours beside them, *outcome* tasks: the windows at the ends of one action's
executions, 1 where the execution succeeded, 0 where it failed (the training
data's ground truth). The task the fine-tuned model then does is exactly this
one, so a share of them in meta-training is what lets 10 steps adapt to
failure detection. Measured on the default data (README, Evaluation): from
the seed's tasks alone the pre-trained model's failure F1 over all actions was
0.44, and 10 balanced steps on labelled ends gave 0.81, barely above the 0.71
of the same steps from random weights; with outcome tasks 0.89 before any
fine-tuning.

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
from services.detector.windows import END, batch_index, check_labels, check_windows

__all__ = [
    "NOT_AN_END",
    "Task",
    "TaskSampler",
    "anneal",
    "fine_tune",
    "fine_tune_batch",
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


NOT_AN_END = -1
"""``ends`` of a window that is no execution's end window: it joins the (action, phase) groups."""


class TaskSampler:
    """Draws binary tasks: of two (action, phase) groups (the seed's), or with probability
    ``outcome_share`` an outcome task of one action (its successful ends 1, its failed ends 0).

    ``ends`` (N,), when given: per window :data:`NOT_AN_END`, or 1 / 0 for the end window of a
    successful / failed execution; end windows go only into outcome tasks, of the actions with both.
    """

    def __init__(
        self,
        action: np.ndarray,
        phase: np.ndarray,
        ends: np.ndarray | None = None,
        outcome_share: float = 0.0,
    ) -> None:
        action = np.asarray(action)
        phase = check_labels(phase, len(action), END + 1, "phase")
        action = check_labels(action, len(action), int(action.max(initial=0)) + 1, "action")
        ends = np.full(len(action), NOT_AN_END) if ends is None else np.asarray(ends)
        if ends.shape != action.shape or not np.isin(ends, (NOT_AN_END, 0, 1)).all():
            raise DatasetError(f"ends must be {action.shape} of -1 (not an end), 0 or 1; got {ends.shape}")
        keys = np.where(ends == NOT_AN_END, action * (END + 1) + phase, -1)
        self.groups = [np.flatnonzero(keys == k) for k in np.unique(keys) if k >= 0]
        if len(self.groups) < 2:
            raise DatasetError(
                f"Reptile needs windows of at least two (action, phase) groups; got {len(self.groups)}"
            )
        self.outcomes = [
            Task(np.flatnonzero((action == a) & (ends == 1)), np.flatnonzero((action == a) & (ends == 0)))
            for a in np.unique(action)
        ]
        self.outcomes = [t for t in self.outcomes if len(t.positive) and len(t.negative)]
        if outcome_share and not self.outcomes:
            raise DatasetError("outcome tasks need the end windows of an action's successes and failures")
        self.outcome_share = outcome_share

    def sample(self, rng: np.random.Generator) -> Task:
        """An outcome task (probability ``outcome_share``), else two different groups, the first 1."""
        if self.outcome_share and rng.random() < self.outcome_share:
            return self.outcomes[rng.integers(len(self.outcomes))]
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


def fine_tune_labels(phase: np.ndarray) -> np.ndarray:
    """The seed's fine-tuning labels for one action's windows from demonstrations: 1 on the end phase,
    0 elsewhere (every demonstration succeeds). From labelled executions the examples are their end
    windows, 1 where the execution succeeded (:meth:`~.examples.EndWindows.of_label`)."""
    phase = check_labels(phase, len(np.asarray(phase)), END + 1, "phase")
    return (phase == END).astype(np.int64)


DEFAULT_FINE_TUNE = FineTuneConfig()


def fine_tune(
    model: DetectModel, x: np.ndarray, labels: np.ndarray, config: FineTuneConfig = DEFAULT_FINE_TUNE
) -> tuple[DetectModel, list[float]]:
    """A fine-tuned copy of pre-trained ``model`` on windows ``x`` (N, T, F) with binary ``labels`` (N,).

    The pre-trained model is left as it was, so one pre-training serves every
    action. ``config.head_only``: the encoder runs as it judges (no dropout, no gradients) and only
    the output layer learns. Returns (fine-tuned model in eval mode, loss of each step).
    """
    x = check_windows(x, window=model.config.window, n_features=model.config.n_features)
    labels = check_labels(labels, len(x), 2)
    rng = np.random.default_rng(config.seed)
    tuned = copy.deepcopy(model)
    trained = tuned.out if config.head_only else tuned
    tuned.requires_grad_(False).eval()
    trained.requires_grad_(True).train()
    optimizer = inner_optimizer(trained, config.lr)
    xs, ys = torch.from_numpy(x), torch.from_numpy(labels)
    with torch.random.fork_rng():
        torch.manual_seed(config.seed)
        batches = (
            fine_tune_batch(xs, ys, rng, config.batch_size, config.balanced) for _ in range(config.steps)
        )
        losses = [gradient_step(tuned, optimizer, bx, by) for bx, by in batches]
    return tuned.requires_grad_(True).eval(), losses


def fine_tune_batch(
    xs: torch.Tensor, ys: torch.Tensor, rng: np.random.Generator, batch_size: int, balanced: bool = False
) -> tuple[torch.Tensor, torch.Tensor]:
    """Every window (``batch_size`` 0 or >= N), or ``batch_size`` drawn: at random, or ``balanced``
    half of each class (with replacement where a class has fewer: a label's few failures)."""
    if not 0 < batch_size < len(ys):
        return xs, ys
    index = torch.from_numpy(batch_index(rng, ys.numpy(), batch_size, balanced))
    return xs[index], ys[index]
