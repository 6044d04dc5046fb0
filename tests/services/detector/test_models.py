"""The two networks: the seed's sizes, their output shapes, and that training lowers their loss."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from services.detector.config import ActionModelConfig, DetectModelConfig, SupervisedConfig
from services.detector.errors import DatasetError
from services.detector.models import ActionModel, DetectModel, Normalizer, probabilities, read_samples
from services.detector.training import train_supervised
from tests.services.detector.synthetic import FEATURES, LABELS


def test_action_model_has_the_seeds_layers_and_gives_one_logit_per_action():
    model = ActionModel(ActionModelConfig(n_features=65, n_labels=4))
    assert (model.lstm.hidden_size, model.lstm.bidirectional, model.lstm.num_layers) == (128, True, 2)
    first, second = (block[0] for block in model.blocks)
    assert (first.in_features, first.out_features, second.out_features) == (256, 128, 64)
    assert model.dropout.p == 0.5
    assert model(torch.randn(3, 200, 65)).shape == (3, 4)


def test_detect_model_has_the_seeds_layers_and_gives_two_logits():
    model = DetectModel(DetectModelConfig(n_features=65))
    attention = model.encoder.layers[0].self_attn
    assert (attention.embed_dim, attention.num_heads, model.encoder.layers[0].dropout.p) == (64, 8, 0.5)
    assert model.encoder.layers[0].linear1.out_features == 64
    assert model(torch.randn(3, 200, 65)).shape == (3, 2)


def test_downsampled_models_take_full_windows(action_config, detect_config):
    x = torch.randn(2, action_config.window, action_config.n_features)
    assert ActionModel(action_config)(x).shape == (2, action_config.n_labels)
    assert DetectModel(detect_config)(x).shape == (2, 2)


@pytest.mark.parametrize(("window", "downsample"), [(200, 4), (200, 3), (41, 4), (7, 1)])
def test_a_downsampled_window_is_read_back_from_its_last_sample(window, downsample):
    x = torch.arange(window, dtype=torch.float32)[None, :, None]
    read = read_samples(x, downsample)[0, :, 0]
    assert read[-1] == window - 1 and len(read) == -(-window // downsample)
    assert (read.diff() == downsample).all()


def test_the_detect_model_sees_a_change_in_the_last_sample_alone(detect_config):
    model = DetectModel(detect_config).eval()
    x = torch.zeros(1, detect_config.window, detect_config.n_features)
    moved = x.clone()
    moved[0, -1] = 5.0
    assert not torch.allclose(model(x), model(moved))


def test_the_normalizer_takes_the_statistics_of_every_sample_however_it_is_chunked():
    x = torch.randn(7, 40, 3) * torch.tensor([1e-3, 1.0, 50.0]) + torch.tensor([1.0, -2.0, 300.0])
    x[..., 0] = 4.0  # a feature that never varies is passed through unscaled
    normalizer = Normalizer(3)
    normalizer.fit(x, chunk=33)
    flat = x.reshape(-1, 3).double()
    torch.testing.assert_close(normalizer.mean, flat.mean(0).float())
    torch.testing.assert_close(normalizer.std[1:], flat.std(0, unbiased=False)[1:].float())
    assert normalizer.std[0] == 1.0


def test_probabilities_sum_to_one_and_leave_the_training_mode(action_config, windows):
    model = ActionModel(action_config).train()
    p = probabilities(model, windows[0][:5])
    assert p.shape == (5, action_config.n_labels)
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=1e-5)
    assert model.training


def test_windows_of_the_wrong_length_are_refused_naming_the_length(action_config):
    with pytest.raises(DatasetError, match="T = 30 samples; the model takes 40"):
        probabilities(ActionModel(action_config), np.zeros((1, 30, action_config.n_features), np.float32))


def test_training_the_action_model_lowers_its_loss(action_config, windows):
    x, y = windows
    result = train_supervised(
        action_config,
        x,
        y,
        SupervisedConfig(steps=60, batch_size=32, lr=3e-3),
        features=FEATURES,
        labels=LABELS,
    )
    assert np.mean(result.losses[-5:]) < 0.75 * np.mean(result.losses[:5])
    assert result.checkpoint.metrics["train_accuracy"] > 0.8  # chance: 1/3


def test_training_the_detect_model_lowers_its_loss(detect_config, windows):
    x, y = windows
    result = train_supervised(
        detect_config,
        x,
        (y == 0).astype(np.int64),
        SupervisedConfig(steps=40, batch_size=32, lr=3e-3),
        features=FEATURES,
        labels=["failure", "success"],
    )
    assert np.mean(result.losses[-5:]) < 0.7 * np.mean(result.losses[:5])
    assert result.checkpoint.metrics["train_accuracy"] > 0.8  # chance: 1/2
