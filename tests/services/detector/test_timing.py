"""The inference benchmark reports the model's median per window beside its baseline matmul."""

from __future__ import annotations

import pytest
import torch

from services.detector.models import DetectModel
from services.detector.timing import inference_time


def test_inference_time_is_measured_beside_a_baseline_and_leaves_threads_and_mode(detect_config):
    threads = torch.get_num_threads()
    model = DetectModel(detect_config).train()
    timing = inference_time(model, windows=20, threads=1)
    assert model.training
    assert timing.model_ms > 0 and timing.baseline_ms > 0
    assert timing.ratio == pytest.approx(timing.model_ms / timing.baseline_ms)
    assert (timing.windows, timing.threads) == (20, 1)
    assert torch.get_num_threads() == threads
