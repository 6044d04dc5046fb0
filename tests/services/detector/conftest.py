"""Small models and data for the detector's tests: sizes cut so each test takes seconds on one core."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from services.detector.config import ActionModelConfig, DetectModelConfig
from tests.services.detector.synthetic import N_ACTIONS, N_FEATURES, labelled_windows

WINDOW = 40


@pytest.fixture(autouse=True)
def one_thread():
    """Torch on one thread, as the services run it (two OpenMP threads on a busy 2-core machine crawl)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture
def action_config() -> ActionModelConfig:
    return ActionModelConfig(
        n_features=N_FEATURES, n_labels=N_ACTIONS, window=WINDOW, downsample=2, hidden=16, fc=(16, 8)
    )


@pytest.fixture
def detect_config() -> DetectModelConfig:
    return DetectModelConfig(
        n_features=N_FEATURES, window=WINDOW, downsample=2, d_model=16, heads=4, feedforward=16, layers=1
    )


@pytest.fixture(scope="session")
def windows() -> tuple[np.ndarray, np.ndarray]:
    """128 windows of WINDOW samples with their action labels."""
    return labelled_windows(128, WINDOW, np.random.default_rng(0))
