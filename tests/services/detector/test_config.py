"""Presets: quick fits a CPU, paper restores the seed's counts; bad configs are refused by name."""

from __future__ import annotations

import msgspec
import pytest

from services.detector.config import DetectModelConfig, ReptileConfig, preset
from services.detector.errors import DetectorError


def test_the_paper_preset_has_the_seeds_counts():
    paper = preset("paper")
    assert (paper.reptile.iterations, paper.reptile.inner_steps, paper.reptile.inner_lr) == (50_000, 2, 1e-2)
    assert paper.reptile.outer_step == 1e-3
    assert (paper.action.batch_size, paper.action.lr) == (256, 3e-4)
    assert paper.fine_tune.steps == 10
    assert paper.downsample == 1


def test_the_quick_preset_cuts_iterations_batch_and_sampling_but_keeps_the_fine_tuning_steps():
    quick, paper = preset("quick"), preset("paper")
    assert quick.reptile.iterations < paper.reptile.iterations
    assert quick.action.batch_size < paper.action.batch_size
    assert quick.downsample > 1
    assert quick.fine_tune.steps == 10


def test_an_unknown_preset_is_refused_listing_the_valid_ones():
    with pytest.raises(DetectorError, match="unknown training preset 'fast'; valid: paper, quick"):
        preset("fast")


def test_heads_must_divide_the_model_width():
    with pytest.raises(DetectorError, match="d_model 64 is not a multiple of heads 7"):
        DetectModelConfig(n_features=3, heads=7)


def test_a_misspelt_training_field_is_refused():
    with pytest.raises(msgspec.ValidationError, match="inner_step"):
        msgspec.convert({"inner_step": 3}, ReptileConfig)
