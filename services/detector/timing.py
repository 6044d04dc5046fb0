"""How long one window takes through a model on this CPU, beside a baseline measured in the same run.

The service judges one window at a time (at an action's end, or every few
samples as a monitor), so the figure is the median latency of single windows,
not a batched throughput. The baseline is the model's first matrix product
alone, (steps x F) @ (F x width), timed the same way: the ratio stays
comparable across machines and loads where the milliseconds do not.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch

from services.detector.config import ActionModelConfig
from services.detector.models import ActionModel, DetectModel, read_samples

__all__ = ["InferenceTiming", "inference_time"]


class InferenceTiming(NamedTuple):
    """Median ms per window of the model and of the baseline matmul, their ratio, and how it was measured."""

    model_ms: float
    baseline_ms: float
    ratio: float
    windows: int
    threads: int


def _median_ms(fn: Callable[[torch.Tensor], object], inputs: list[torch.Tensor]) -> float:
    for x in inputs[:5]:
        fn(x)  # warm-up: first calls allocate and pick kernels
    times = []
    for x in inputs:
        start = time.perf_counter()
        fn(x)
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e3)


def inference_time(
    model: ActionModel | DetectModel, windows: int = 200, *, threads: int = 1, seed: int = 0
) -> InferenceTiming:
    """Median latency of ``windows`` random single windows (1, window, F) through ``model`` in eval mode."""
    c = model.config
    width = 4 * c.hidden if isinstance(c, ActionModelConfig) else c.d_model
    generator = torch.Generator().manual_seed(seed)
    inputs = [torch.randn(1, c.window, c.n_features, generator=generator) for _ in range(windows)]
    weight = torch.randn(c.n_features, width, generator=generator)
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    was_training = model.training
    model.eval()
    try:
        with torch.inference_mode():
            model_ms = _median_ms(model, inputs)
            baseline_ms = _median_ms(lambda x: read_samples(x, c.downsample)[0] @ weight, inputs)
    finally:
        torch.set_num_threads(previous)
        model.train(was_training)
    return InferenceTiming(model_ms, baseline_ms, model_ms / baseline_ms, windows, threads)
