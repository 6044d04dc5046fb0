"""The two networks of the second seed: the Action Model (which action is this?) and the Detect Model
(did it end as it should?).

Both take windows (B, T, F) with T = ``config.window`` raw samples and return
logits (B, n_labels); softmax is for inference (:func:`probabilities`),
training uses cross-entropy on the logits. Each standardises its input with
per-feature statistics kept as buffers, so a checkpoint carries the scaling it
was trained with and a caller feeds raw state vectors.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn
from torch.nn import functional

from services.detector.config import ActionModelConfig, DetectModelConfig, ModelConfig
from services.detector.windows import check_windows

__all__ = [
    "ActionModel",
    "DetectModel",
    "Normalizer",
    "build_model",
    "configure_cpu",
    "gradient_step",
    "probabilities",
    "read_samples",
]


def configure_cpu(threads: int = 1) -> None:
    """Set torch up for these CPUs, for the whole process (torch cannot read the denormal setting
    back, so it stays set): ``threads`` OpenMP threads, and denormal floats flushed to zero.

    One thread: on a 2-core machine with the other core busy, two threads made
    a Detect Model step about 3x and one window's inference about 90x slower.
    Flushing denormals: the LSTM's gradients through 200 time steps decay into
    denormal range, where every multiply takes a slow path; the LSTM's forward
    and backward pass over 200 samples took 10x longer with them (4.5 s against
    0.45 s at batch 32). Values below 1e-38 change nothing a detector judges.
    """
    torch.set_num_threads(threads)
    torch.set_flush_denormal(True)


class Normalizer(nn.Module):
    """Per-feature standardisation; features that never vary in the data are passed through unscaled."""

    def __init__(self, n_features: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(n_features))
        self.register_buffer("std", torch.ones(n_features))

    def fit(self, x: torch.Tensor, chunk: int = 1 << 16) -> None:
        """Take the statistics of windows ``x`` (N, T, F): two passes in float64 over ``chunk`` samples
        at a time, since a float64 copy of all windows at once (600 episodes: 2.6 GB of float32
        windows) doubled a training run's memory."""
        flat = x.reshape(-1, x.shape[-1])
        mean = sum(c.double().sum(dim=0) for c in flat.split(chunk)) / len(flat)
        var = sum(((c.double() - mean) ** 2).sum(dim=0) for c in flat.split(chunk)) / len(flat)
        std = var.sqrt()
        self.mean.copy_(mean.float())
        self.std.copy_(torch.where(std > 1e-6, std, torch.ones_like(std)).float())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


def read_samples(x: torch.Tensor, downsample: int) -> torch.Tensor:
    """Every ``downsample``-th sample of windows ``x`` (B, T, F), counted back from the last: the Detect
    Model's verdict is about a window's last sample, so that one is always read (from the first, with
    200 and 4, sample 199 was not). The Action Model's windows are labelled by their middle sample,
    which this reads too at the presets' 200 and 4 (99 = 199 - 25 * 4)."""
    return x[:, (x.shape[1] - 1) % downsample :: downsample]


def _fc_block(n_in: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, n_out), nn.BatchNorm1d(n_out), nn.ReLU())


class ActionModel(nn.Module):
    """Bidirectional stacked LSTM -> FC+BN+ReLU (2·hidden -> 128 -> 64) -> dropout -> linear to the labels.

    The LSTM's last hidden states of both directions (2 x 128 = 256, the seed's
    first FC input) summarise the window. The seed places its dropout after the
    output layer; dropping logits is unusual, so it sits before the output layer.
    """

    def __init__(self, config: ActionModelConfig) -> None:
        super().__init__()
        self.config = config
        self.normalizer = Normalizer(config.n_features)
        self.lstm = nn.LSTM(
            config.n_features, config.hidden, config.lstm_layers, batch_first=True, bidirectional=True
        )
        first, second = config.fc
        self.blocks = nn.Sequential(_fc_block(2 * config.hidden, first), _fc_block(first, second))
        self.dropout = nn.Dropout(config.dropout)
        self.out = nn.Linear(second, config.n_labels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (B, n_labels) of windows ``x`` (B, window, n_features)."""
        x = self.normalizer(read_samples(x, self.config.downsample))
        _, (h, _) = self.lstm(x)
        last = torch.cat([h[-2], h[-1]], dim=1)  # the top layer's forward and backward states
        return self.out(self.dropout(self.blocks(last)))


def _positions(length: int, width: int) -> torch.Tensor:
    """Sinusoidal positional encoding (Vaswani et al. 2017), (length, width)."""
    position = torch.arange(length, dtype=torch.float32)[:, None]
    rate = torch.exp(torch.arange(0, width, 2, dtype=torch.float32) * (-math.log(10000.0) / width))
    table = torch.zeros(length, width)
    table[:, 0::2] = torch.sin(position * rate)
    table[:, 1::2] = torch.cos(position * rate)[:, : width // 2]
    return table


class DetectModel(nn.Module):
    """Linear F -> 64, sinusoidal positions, Transformer encoder (8 heads), mean over time, 2 logits."""

    def __init__(self, config: DetectModelConfig) -> None:
        super().__init__()
        self.config = config
        self.normalizer = Normalizer(config.n_features)
        self.project = nn.Linear(config.n_features, config.d_model)
        self.register_buffer("positions", _positions(config.steps, config.d_model), persistent=False)
        c = config
        layer = nn.TransformerEncoderLayer(
            c.d_model, c.heads, c.feedforward, c.dropout, batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, config.layers, enable_nested_tensor=False)
        self.out = nn.Linear(config.d_model, config.n_labels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (B, n_labels) of windows ``x`` (B, window, n_features)."""
        x = self.project(self.normalizer(read_samples(x, self.config.downsample))) + self.positions
        return self.out(self.encoder(x).mean(dim=1))


def build_model(config: ModelConfig) -> ActionModel | DetectModel:
    """The network ``config`` describes, with fresh weights (seed torch first for reproducible ones)."""
    return ActionModel(config) if isinstance(config, ActionModelConfig) else DetectModel(config)


@torch.no_grad()
def probabilities(model: ActionModel | DetectModel, x: np.ndarray, batch_size: int = 256) -> np.ndarray:
    """Softmax over the labels, (N, n_labels), of windows ``x`` (N, window, F) with the model in eval mode.

    The model's training mode is restored afterwards, so this can be called in
    the middle of a training loop.
    """
    x = check_windows(x, window=model.config.window, n_features=model.config.n_features)
    was_training = model.training
    model.eval()
    try:
        out = [
            torch.softmax(model(torch.from_numpy(x[i : i + batch_size])), dim=1)
            for i in range(0, len(x), batch_size)
        ]
    finally:
        model.train(was_training)
    return torch.cat(out).numpy()


def gradient_step(
    model: nn.Module, optimizer: torch.optim.Optimizer, x: torch.Tensor, y: torch.Tensor
) -> float:
    """One optimizer step of cross-entropy between the logits of windows ``x`` and labels ``y``; its loss."""
    optimizer.zero_grad()
    loss = functional.cross_entropy(model(x), y)
    loss.backward()
    optimizer.step()
    return loss.item()
