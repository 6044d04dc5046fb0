"""What a model is (architecture) and how it is trained, as strict Structs that go into checkpoints.

The architecture Structs (:class:`ActionModelConfig`, :class:`DetectModelConfig`)
are tagged, so a checkpoint says which model it holds and loading can name the
field that differs. Their defaults are the seed's layer sizes (second seed,
supplementary section 2). The training Structs hold counts only; the
:data:`PRESETS` pick them: ``quick`` fits a 2-core CPU in minutes, ``paper``
restores the seed's counts, ``smoke`` (``rtamp detector train --quick``) cuts
the loops further for a small model whose run, data collection included, takes
a few minutes on a fresh clone.
"""

from __future__ import annotations

from typing import Annotated

import msgspec

from services.detector.errors import DetectorError

__all__ = [
    "DETECT_LABELS",
    "PRESETS",
    "ActionModelConfig",
    "DetectModelConfig",
    "FineTuneConfig",
    "ModelConfig",
    "Preset",
    "ReptileConfig",
    "SupervisedConfig",
    "preset",
]

Positive = Annotated[int, msgspec.Meta(ge=1)]
Rate = Annotated[float, msgspec.Meta(ge=0.0, lt=1.0)]
LearningRate = Annotated[float, msgspec.Meta(gt=0.0)]

DETECT_LABELS = ("failure", "success")
"""The Detect Model's two logits: index 1 is "this window ends the action as it should"."""


class ActionModelConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True, tag="action"):
    """The Action Model: bidirectional stacked LSTM, two FC blocks with batch norm and ReLU, dropout, linear.

    ``window`` is the length in samples of the windows it takes (the seed's 200 at
    100 Hz); it reads every ``downsample``-th sample of them, which is how the
    quick preset cuts the LSTM's cost without changing what the service feeds it.
    ``lstm_layers``: the seed says "stacked" without a count; 2 is the smallest stack.
    """

    n_features: Positive
    n_labels: Annotated[int, msgspec.Meta(ge=2)]
    window: Positive = 200
    downsample: Positive = 1
    hidden: Positive = 128
    lstm_layers: Positive = 2
    fc: tuple[Positive, Positive] = (128, 64)
    dropout: Rate = 0.5

    @property
    def steps(self) -> int:
        """Samples of a window the model reads after downsampling."""
        return -(-self.window // self.downsample)


class DetectModelConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True, tag="detect"):
    """The Detect Model: input projection, positional encoding, Transformer encoder, mean pooling, linear.

    The seed gives key/query/value size 64, hidden size 64, 8 heads, dropout 0.5;
    we read "key/query/value 64" as the model width (``d_model``, split over the
    heads) and "hidden size 64" as the feed-forward width. It gives no layer
    count: 2 layers is our choice.
    """

    n_features: Positive
    n_labels: Annotated[int, msgspec.Meta(ge=2)] = 2
    window: Positive = 200
    downsample: Positive = 1
    d_model: Positive = 64
    heads: Positive = 8
    feedforward: Positive = 64
    layers: Positive = 2
    dropout: Rate = 0.5

    def __post_init__(self) -> None:
        if self.d_model % self.heads:
            raise DetectorError(
                f"DetectModelConfig: d_model {self.d_model} is not a multiple of heads {self.heads}"
            )

    @property
    def steps(self) -> int:
        """Samples of a window the model reads after downsampling."""
        return -(-self.window // self.downsample)


ModelConfig = ActionModelConfig | DetectModelConfig


class SupervisedConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Plain supervised training (the Action Model; a Detect Model trained from scratch).

    Batches are drawn at random each step (no epochs), so a resumed run needs
    only the step, the weights, the optimizer and the random states; ``balanced``
    draws the same number of windows of each class (a Detect Model's failures
    are a few percent to a third of a label's executions).
    """

    steps: Positive = 300
    batch_size: Annotated[int, msgspec.Meta(ge=2)] = 32
    lr: LearningRate = 3e-4
    seed: int = 0
    save_every: Positive = 50
    balanced: bool = False
    threads: Positive = 1


class ReptileConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Reptile pre-training of the Detect Model (Nichol et al. 2018).

    Each iteration samples a binary task, takes ``inner_steps`` Adam steps of
    ``inner_lr`` on it (batches of ``shots`` windows per class), then moves the
    weights a fraction eps of the way to where the inner loop ended; eps falls
    linearly from ``outer_step`` to ``outer_step_final`` over the iterations, as
    in Nichol et al. (the seed gives the meta learning rate, 1e-3, not a schedule).
    ``outcome_tasks``: the share of iterations that draw an outcome task (one
    action's successful vs failed execution ends, :class:`~.reptile.TaskSampler`)
    instead of the seed's (action, phase) pair; 0 is the seed's pre-training.
    """

    iterations: Positive = 1500
    inner_steps: Positive = 2
    inner_lr: LearningRate = 1e-2
    shots: Positive = 8
    outer_step: Annotated[float, msgspec.Meta(gt=0.0, le=1.0)] = 0.5
    outer_step_final: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.0
    outcome_tasks: Annotated[float, msgspec.Meta(ge=0.0, le=1.0)] = 0.5
    seed: int = 0
    save_every: Positive = 250
    threads: Positive = 1


class FineTuneConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Fine-tuning a pre-trained Detect Model to one action; the defaults are the seed's 10 gradient steps
    at the inner loop's rate (from the demonstrations; the executions' preset is longer and slower).

    It uses the inner loop's optimizer, which is what Reptile's weights were
    meta-trained to adapt with. ``batch_size`` 0 means every window each step;
    ``balanced`` draws half of each batch from each class (a label's failures are
    a few percent to a third of its executions). ``head_only`` steps the output
    layer alone, the encoder kept as pre-trained.
    """

    steps: Positive = 10
    lr: LearningRate = 1e-2
    batch_size: Annotated[int, msgspec.Meta(ge=0)] = 0
    balanced: bool = False
    head_only: bool = False
    seed: int = 0
    threads: Positive = 1


def _executions_fine_tune(steps: int = 300) -> FineTuneConfig:
    """Fine-tuning from executions: all weights, with scratch training's counts and rate (``steps`` of
    balanced batches of 32 at 3e-4: 300 in ``quick``), so the two differ in their starting weights (and
    Adam's beta1, the inner loop's 0), not in how long or how fast they learn.

    Thousands of labelled windows are not the seed's few: 10 steps at the inner rate swung labels from
    one run to the next (pick's F1 1.00, then 0.34), and the output layer alone stayed below the model
    trained from scratch on every label where they differed (README, Measured)."""
    return FineTuneConfig(steps=steps, lr=3e-4, batch_size=32, balanced=True)


def _balanced_scratch() -> SupervisedConfig:
    """A Detect Model from scratch: supervised training's default counts, in balanced batches."""
    return SupervisedConfig(balanced=True)


class Preset(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Everything a training run counts: model downsampling, the dataset's window stride, the loops.

    ``window_stride`` is how far apart (in samples) the data collection cuts its
    sliding windows; the seed gives none, so ``paper`` uses 10 (0.1 s at 100 Hz).
    ``fine_tune`` adapts to the few windows of the demonstrations, all of them each
    step; ``fine_tune_executions`` to one label's executions, thousands of windows
    in the default dataset, so each of its steps draws a batch (a full batch of
    1,700 windows took 4 s a step). ``end_windows`` windows of each execution at its
    end, ``end_spacing`` samples apart (the last is the judged one), are the outcome
    tasks' and the executions' fine-tuning examples. ``scratch`` trains the same
    architecture from random weights on those examples, for comparison.
    """

    name: str
    downsample: Positive
    window_stride: Positive
    action: SupervisedConfig
    reptile: ReptileConfig
    fine_tune: FineTuneConfig
    fine_tune_executions: FineTuneConfig = msgspec.field(default_factory=_executions_fine_tune)
    scratch: SupervisedConfig = msgspec.field(default_factory=_balanced_scratch)
    end_windows: Positive = 4
    end_spacing: Positive = 10


PRESETS: dict[str, Preset] = {
    "quick": Preset(
        name="quick",
        downsample=4,
        window_stride=25,
        action=SupervisedConfig(),
        reptile=ReptileConfig(),
        fine_tune=FineTuneConfig(),
    ),
    "smoke": Preset(
        name="smoke",
        downsample=4,
        window_stride=25,
        action=SupervisedConfig(steps=120, save_every=40),
        reptile=ReptileConfig(iterations=400, save_every=100),
        fine_tune=FineTuneConfig(),
        fine_tune_executions=_executions_fine_tune(steps=120),
        scratch=SupervisedConfig(steps=120, save_every=40, balanced=True),
    ),
    "paper": Preset(
        name="paper",
        downsample=1,
        window_stride=10,
        action=SupervisedConfig(steps=20_000, batch_size=256, lr=3e-4, save_every=500),
        reptile=ReptileConfig(
            iterations=50_000, inner_steps=2, inner_lr=1e-2, shots=16, outer_step=1e-3, save_every=1000
        ),
        fine_tune=FineTuneConfig(steps=10, lr=1e-2),
        scratch=SupervisedConfig(steps=20_000, batch_size=256, lr=3e-4, save_every=500, balanced=True),
    ),
}


def preset(name: str) -> Preset:
    """The preset called ``name``; an unknown name is an error listing the valid ones."""
    try:
        return PRESETS[name]
    except KeyError:
        valid = ", ".join(sorted(PRESETS))
        raise DetectorError(f"unknown training preset {name!r}; valid: {valid}") from None
