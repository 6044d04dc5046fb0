"""The training examples of every model the detector trains, cut from a dataset and demonstrations the one
way the service judges them.

An *execution* is consecutive samples of one plan action with one label (the dataset's ``executions``);
every window of it is cut from its own samples by :mod:`.windows` (padded at the front with its first
sample), each sample with its execution inputs (:mod:`.inputs`), so what training sees at an execution's
end is exactly what the service judges there: :func:`execution_end_windows`. The Action Model's windows
are of the state vectors alone. The arrays:

==============================  ============================================================================
function                        what it gives
==============================  ============================================================================
:func:`action_windows`          the Action Model's: sliding windows over each episode, labelled by their
                                middle sample's label (what segmentation's vote assumes)
:func:`execution_windows`       the Detect Model's: each execution's phase windows, with its label and
                                success (Reptile groups by (label, phase); fine-tuning per label)
:func:`demo_examples`           fine-tuning from demonstrations: segmented by the Action Model, each
                                segment's end phase labelled 1, and how well the segmentation matched
:func:`execution_end_windows`   the last window of every execution with its label and success (evaluation);
                                with ``count`` > 1 also a few just before it (Reptile's outcome tasks,
                                fine-tuning from executions)
==============================  ============================================================================

Windows are float32 and cut ``stride`` samples apart into one preallocated array (the default dataset's
187k samples at stride 25 are about 7.5k windows, 0.6 GB at 200 x 107): the overlapping windows of
everything at stride 1 are never made. This module reads a dataset through the attributes it needs
(:class:`RandomData`, :class:`DemoData`), so the service's package does not import the collector.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np

from services.detector.errors import DatasetError
from services.detector.inputs import detect_names, execution_inputs
from services.detector.labels import IDLE
from services.detector.models import ActionModel
from services.detector.reptile import fine_tune_labels
from services.detector.segmentation import Segmentation, segment
from services.detector.windows import last_window, phase_windows, sliding_windows

__all__ = [
    "ActionWindows",
    "DemoData",
    "DemoExamples",
    "EndWindows",
    "ExecutionWindows",
    "RandomData",
    "action_windows",
    "demo_examples",
    "execution_end_windows",
    "execution_windows",
]


class _Executions(Protocol):
    label: np.ndarray
    success: np.ndarray
    start: np.ndarray
    stop: np.ndarray


class RandomData(Protocol):
    """What is read of a dataset (``cli.detector.collect.store.Dataset``)."""

    @property
    def path(self) -> Path: ...
    @property
    def manifest(self) -> dict[str, Any]: ...
    @property
    def features(self) -> np.ndarray: ...
    @property
    def labels(self) -> np.ndarray: ...
    @property
    def episodes(self) -> np.ndarray: ...
    @property
    def executions(self) -> _Executions: ...
    @property
    def feature_names(self) -> tuple[str, ...]: ...
    @property
    def label_names(self) -> tuple[str, ...]: ...
    @property
    def sources(self) -> list[dict[str, Any]]: ...
    def label_counts(self) -> dict[str, dict[str, int]]: ...


class _Segment(Protocol):
    label: str
    start: int
    stop: int


class DemoData(Protocol):
    """What is read of demonstrations (``cli.detector.collect.store.Demos``)."""

    @property
    def trajectories(self) -> list[np.ndarray]: ...
    @property
    def segments(self) -> list[list[_Segment]]: ...
    @property
    def manifest(self) -> dict[str, Any]: ...


class ActionWindows(NamedTuple):
    """The Action Model's examples: windows (N, T, F) and each one's label index (N,)."""

    x: np.ndarray
    label: np.ndarray


class ExecutionWindows(NamedTuple):
    """Every execution's phase windows (N, T, F), and per window (N,): its execution's label index, its
    phase, its execution's success and index."""

    x: np.ndarray
    label: np.ndarray
    phase: np.ndarray
    success: np.ndarray
    execution: np.ndarray


class EndWindows(NamedTuple):
    """Windows at executions' ends (E, T, F), and each one's execution label index, success and index (E,)."""

    x: np.ndarray
    label: np.ndarray
    success: np.ndarray
    execution: np.ndarray

    def of_label(self, label: int) -> tuple[np.ndarray, np.ndarray]:
        """The windows of executions labelled ``label`` and their fine-tuning labels: 1 at a successful
        execution's end, 0 at a failed one's (what the detector answers there)."""
        mine = self.label == label
        return self.x[mine], self.success[mine].astype(np.int64)


class DemoExamples(NamedTuple):
    """Fine-tuning examples per label name: (windows, labels); and the segmentation's agreement with the
    demonstrations' true segments (``accuracy`` per sample, ``per_demo``, ``sequences``)."""

    by_label: dict[str, tuple[np.ndarray, np.ndarray]]
    segmentation: dict[str, Any]


Cut = Callable[[np.ndarray, int, int], tuple[np.ndarray, np.ndarray]]


def _stack(trajectories: Sequence[np.ndarray], cut: Cut, window: int, stride: int) -> tuple[np.ndarray, ...]:
    """Windows of every trajectory, cut by ``cut`` (sliding or phase windows) into one float32 array;
    returns (windows, owner: the trajectory each came from, what ``cut`` gives per window)."""
    if not trajectories:
        raise DatasetError("no trajectories to cut windows from")
    empty = [i for i, t in enumerate(trajectories) if len(t) == 0]
    if empty:
        raise DatasetError(f"trajectories {empty[:5]} have no samples")
    counts = [(len(t) - 1) // stride + 1 for t in trajectories]
    x = np.empty((sum(counts), window, trajectories[0].shape[1]), dtype=np.float32)
    extra = np.empty(len(x), dtype=np.int64)
    at = 0
    for trajectory, n in zip(trajectories, counts, strict=True):
        x[at : at + n], extra[at : at + n] = cut(trajectory, window, stride)
        at += n
    return x, np.repeat(np.arange(len(trajectories)), counts), extra


def _episode_spans(episodes: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of one episode index (a dataset keeps each episode's samples together)."""
    edges = np.flatnonzero(np.diff(episodes)) + 1
    bounds = [0, *edges.tolist(), len(episodes)]
    return list(itertools.pairwise(bounds))


def action_windows(data: RandomData, window: int, stride: int) -> ActionWindows:
    """Sliding windows over each episode's samples every ``stride`` samples (an episode's last sample
    always ends one), labelled with the label of their middle sample (its first, for a window whose
    middle lies in the padding before the episode).

    The middle, not the last sample: the Action Model's one use is :func:`~.segmentation.segment`,
    whose windows vote for every sample they cover, which puts a boundary where it belongs only when a
    window's label is its middle's; labelled by their last sample, every boundary came half a window
    (1 s at 200 samples) early.
    """
    spans = _episode_spans(data.episodes)
    x, owner, ends = _stack([data.features[a:b] for a, b in spans], sliding_windows, window, stride)
    starts = np.array([a for a, _ in spans], dtype=np.int64)
    return ActionWindows(x, data.labels[starts[owner] + np.maximum(ends - window // 2, 0)])


def _execution_states(data: RandomData, index: np.ndarray) -> list[np.ndarray]:
    """The state vectors of each execution of ``index`` (views of the dataset's samples)."""
    ex = data.executions
    return [data.features[ex.start[i] : ex.stop[i]] for i in index]


def execution_windows(data: RandomData, window: int, stride: int) -> ExecutionWindows:
    """Each execution's :func:`~.windows.phase_windows` of its own samples with their execution inputs,
    with its label and success."""
    ex, names = data.executions, data.feature_names
    inputs = [execution_inputs(t, names) for t in _execution_states(data, np.arange(len(ex.label)))]
    x, owner, phase = _stack(inputs, phase_windows, window, stride)
    return ExecutionWindows(x, ex.label[owner].astype(np.int64), phase, ex.success[owner].astype(bool), owner)


def execution_end_windows(
    data: RandomData,
    window: int,
    executions: np.ndarray | None = None,
    *,
    count: int = 1,
    spacing: int = 10,
) -> EndWindows:
    """The window the service judges at the end of each execution (of ``executions``, all by default):
    its own last ``window`` samples, padded at the front with its first (the last sliding window), with
    their execution inputs from its first sample: the service's own computation
    (:class:`~.judge.Judge`), which keeps no more of an execution than that.

    ``count`` > 1 adds, per execution, the windows ending ``spacing``, 2 ``spacing``, ... samples before
    its end (as long as it is; each cut the same way from the samples up to its end): the training
    examples of "did it end as it should", a few nearly-final views of each outcome rather than one.
    The first window of each execution is always its end's.
    """
    if count < 1 or spacing < 1:
        raise DatasetError(f"count and spacing must be >= 1; got count {count}, spacing {spacing}")
    index = np.arange(len(data.executions.label)) if executions is None else np.asarray(executions)
    if len(index) == 0:
        raise DatasetError("no executions to cut end windows from")
    names = data.feature_names
    states = _execution_states(data, index)
    cuts = [(k, stop) for k, t in enumerate(states) for stop in range(len(t), 0, -spacing)[:count]]
    x = np.empty((len(cuts), window, len(detect_names(names))), dtype=np.float32)
    for row, (k, stop) in enumerate(cuts):
        states_window = last_window(states[k][max(0, stop - window) : stop], window)[0]
        x[row] = execution_inputs(states_window, names, first=states[k][0])
    owner = index[np.array([k for k, _ in cuts])]
    ex = data.executions
    return EndWindows(x, ex.label[owner].astype(np.int64), ex.success[owner].astype(bool), owner)


def _truth(segments: Sequence[_Segment], length: int, names: tuple[str, ...]) -> np.ndarray:
    per_sample = np.full(length, -1, dtype=np.int64)
    for s in segments:
        if s.label not in names:
            raise DatasetError(f"a demonstration segment has label {s.label!r}; labels: {', '.join(names)}")
        per_sample[s.start : s.stop] = names.index(s.label)
    return per_sample


def demo_examples(
    model: ActionModel,
    demos: DemoData,
    names: tuple[str, ...],
    window: int,
    stride: int,
    *,
    state: Sequence[str],
) -> DemoExamples:
    """The demonstrations (state vectors named ``state``) segmented by the Action Model (labels
    ``names``, its outputs); each segment of a label but idle taken as an execution and cut into its
    phase windows, its end phase labelled 1 (the seed fine-tunes on the segmentation's outcome, not on
    the true segments, which only judge it)."""
    if not demos.trajectories:
        raise DatasetError("no demonstrations to fine-tune from")
    spans: dict[str, list[np.ndarray]] = {}
    found = [segment(model, trajectory) for trajectory in demos.trajectories]
    for trajectory, segmentation in zip(demos.trajectories, found, strict=True):
        for s in segmentation.segments:
            if names[s.label] != IDLE:
                span = execution_inputs(trajectory[s.start : s.end], state)
                spans.setdefault(names[s.label], []).append(span)
    by_label = {}
    for label, trajectories in sorted(spans.items(), key=lambda kv: names.index(kv[0])):
        x, _, phase = _stack(trajectories, phase_windows, window, stride)
        by_label[label] = (x, fine_tune_labels(phase))
    return DemoExamples(by_label, _agreement(demos, found, names))


def _actions(sequence: list[str]) -> list[str]:
    return [label for label in sequence if label != IDLE]


def _agreement(demos: DemoData, found: list[Segmentation], names: tuple[str, ...]) -> dict[str, Any]:
    """How the segmentations agree with the true segments: per sample, per demonstration, as sequences
    (``sequences_matched``: idle included; ``actions_matched``: the actions alone, in order)."""
    per_demo, sequences, right = [], [], 0
    for trajectory, segments, segmentation in zip(demos.trajectories, demos.segments, found, strict=True):
        hits = int((segmentation.per_sample == _truth(segments, len(trajectory), names)).sum())
        right += hits
        per_demo.append(round(hits / len(trajectory), 4))
        sequences.append(
            {"true": [s.label for s in segments], "found": [names[i] for i in segmentation.sequence]}
        )
    return {
        "accuracy": round(right / sum(len(t) for t in demos.trajectories), 4),
        "sequences_matched": sum(s["true"] == s["found"] for s in sequences),
        "actions_matched": sum(_actions(s["true"]) == _actions(s["found"]) for s in sequences),
        "per_demo": per_demo,
        "sequences": sequences,
    }
