"""Segmenting a demonstration into its action sequence with the Action Model (the seed's case study, 4.1).

Windows slide over the trajectory; each window's predicted action is a vote
for every sample it covers, and each sample takes the action most windows
covering it voted for. The trajectory is padded by half a window at both ends
(with its first and last samples), so every sample is covered by as many
windows as any other and a boundary lands where the windows' centres cross it.
Runs of one action shorter than ``min_length`` are noise: each is split between
its neighbours at its middle, shortest first.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import numpy as np

from services.detector.errors import DatasetError
from services.detector.models import ActionModel, probabilities

__all__ = ["Segment", "Segmentation", "runs", "segment", "vote"]


class Segment(NamedTuple):
    """One action of a segmented trajectory: its label and samples [start, end)."""

    label: int
    start: int
    end: int


class Segmentation(NamedTuple):
    """The segments in order, their labels as the action sequence, and each sample's label (T,)."""

    segments: list[Segment]
    sequence: list[int]
    per_sample: np.ndarray


def vote(starts: np.ndarray, labels: np.ndarray, window: int, length: int, n_labels: int) -> np.ndarray:
    """Each sample's majority label (length,) from windows starting at ``starts`` voting ``labels``.

    ``starts`` may be negative or run past ``length`` (windows over padding);
    only the samples inside [0, length) are counted. Ties go to the lower label.
    """
    counts = np.zeros((length + 1, n_labels), dtype=np.int64)
    begin = np.clip(starts, 0, length)
    end = np.clip(starts + window, 0, length)
    np.add.at(counts, (begin, labels), 1)
    np.add.at(counts, (end, labels), -1)
    covered = np.cumsum(counts, axis=0)[:length]
    if (covered.sum(axis=1) == 0).any():
        raise DatasetError(f"some samples of the {length}-sample trajectory are covered by no window")
    return covered.argmax(axis=1)


def _as_runs(per_sample: np.ndarray) -> list[Segment]:
    change = np.flatnonzero(np.diff(per_sample)) + 1
    bounds = [0, *change.tolist(), len(per_sample)]
    return [Segment(int(per_sample[a]), a, b) for a, b in itertools.pairwise(bounds)]


def runs(per_sample: np.ndarray, min_length: int) -> list[Segment]:
    """Runs of equal labels, the ones shorter than ``min_length`` absorbed by their neighbours.

    The shortest short run goes first; its first half joins the run before it,
    the second half the run after (all of it where it has one neighbour only).
    """
    labels = np.asarray(per_sample).copy()
    while True:
        found = _as_runs(labels)
        short = [i for i, s in enumerate(found) if s.end - s.start < min_length]
        if not short or len(found) == 1:
            return found
        i = min(short, key=lambda k: found[k].end - found[k].start)
        run = found[i]
        middle = (run.start + run.end) // 2 if 0 < i < len(found) - 1 else (run.end if i > 0 else run.start)
        if i > 0:
            labels[run.start : middle] = found[i - 1].label
        if i < len(found) - 1:
            labels[middle : run.end] = found[i + 1].label


def segment(
    model: ActionModel, trajectory: np.ndarray, *, stride: int = 10, min_length: int = 50
) -> Segmentation:
    """The action sequence of ``trajectory`` (T, F): windows every ``stride`` samples vote, short runs go.

    ``min_length`` is in samples (0.5 s at 100 Hz by default); the action labels
    are the model's output indices.
    """
    t = np.asarray(trajectory, dtype=np.float32)
    window, n_features = model.config.window, model.config.n_features
    if t.ndim != 2 or len(t) == 0 or t.shape[1] != n_features:
        raise DatasetError(f"a trajectory must have shape (T, {n_features}), T >= 1; got {t.shape}")
    if not 1 <= stride <= window // 2 or min_length < 1:
        raise DatasetError(
            f"stride must lie in [1, window/2 = {window // 2}] (every sample covered) and min_length be >= 1;"
            f" got stride {stride}, min_length {min_length}"
        )
    half = window // 2
    padded = np.concatenate([np.repeat(t[:1], half, axis=0), t, np.repeat(t[-1:], window - half, axis=0)])
    starts = np.arange(0, len(padded) - window + 1, stride)
    views = np.lib.stride_tricks.sliding_window_view(padded, window, axis=0)[starts].transpose(0, 2, 1)
    labels = probabilities(model, np.ascontiguousarray(views)).argmax(axis=1)
    per_sample = vote(starts - half, labels, window, len(t), model.config.n_labels)
    segments = runs(per_sample, min_length)
    merged = np.concatenate([np.full(s.end - s.start, s.label) for s in segments])
    return Segmentation(segments, [s.label for s in segments], merged)
