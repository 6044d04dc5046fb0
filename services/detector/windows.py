"""The array interface of the detector: windows (N, T, F) float32 with integer labels, and how to cut them.

A dataset is plain arrays, so data collection can store it as npz and the
service can feed live samples the same way:

- ``x``: (N, T, F) float32 windows of T consecutive state vectors of F features;
- ``action``: (N,) int64 action label index per window (the Action Model's target);
- ``phase``: (N,) int64 in :data:`PHASES` order, which third of its action the
  window's last sample lies in (Reptile's groups; the end phase is what
  fine-tuning labels 1);
- ``label``: (N,) int64 binary labels of a Detect Model task (1 = success).

A window always ends at the sample it judges and looks back T samples, which
is what the service has at an action's end; a trajectory shorter than T is
padded at the front with its first sample.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from services.detector.errors import DatasetError

__all__ = [
    "END",
    "PHASES",
    "batch_index",
    "check_labels",
    "check_windows",
    "last_window",
    "phase_of",
    "phase_windows",
    "sliding_windows",
]

PHASES = ("start", "middle", "end")
END = PHASES.index("end")


def check_windows(x: np.ndarray, *, window: int | None = None, n_features: int | None = None) -> np.ndarray:
    """``x`` as a float32 (N, T, F) array, or an error naming the shape, type or values that are wrong."""
    x = np.asarray(x)
    if x.ndim != 3:
        raise DatasetError(f"windows must have shape (N, T, F); got shape {x.shape}")
    if len(x) == 0:
        raise DatasetError("windows are empty (N = 0)")
    if window is not None and x.shape[1] != window:
        raise DatasetError(f"windows have T = {x.shape[1]} samples; the model takes {window}")
    if n_features is not None and x.shape[2] != n_features:
        raise DatasetError(f"windows have F = {x.shape[2]} features; the model takes {n_features}")
    if not np.issubdtype(x.dtype, np.floating):
        raise DatasetError(f"windows must be floating point; got dtype {x.dtype}")
    x = x.astype(np.float32, copy=False)
    if not np.isfinite(x).all():
        bad = np.argwhere(~np.isfinite(x))[0]
        at = f"window {bad[0]}, sample {bad[1]}, feature {bad[2]}"
        raise DatasetError(f"windows hold a non-finite value at {at}")
    return x


def check_labels(y: np.ndarray, n: int, n_labels: int, name: str = "labels") -> np.ndarray:
    """``y`` as an int64 (n,) array of values in [0, n_labels), or an error naming ``name``."""
    y = np.asarray(y)
    if y.shape != (n,):
        raise DatasetError(f"{name} must have shape ({n},), one per window; got {y.shape}")
    if not np.issubdtype(y.dtype, np.integer):
        raise DatasetError(f"{name} must be integers; got dtype {y.dtype}")
    if n and (y.min() < 0 or y.max() >= n_labels):
        raise DatasetError(f"{name} must lie in [0, {n_labels}); got values from {y.min()} to {y.max()}")
    return y.astype(np.int64, copy=False)


def batch_index(rng: np.random.Generator, y: np.ndarray, size: int, balanced: bool = False) -> np.ndarray:
    """Indices of one training batch of labels ``y``: ``size`` drawn without replacement, or
    ``balanced`` ``size // classes`` (at least 1) of each class present, with replacement where a
    class has fewer (a label's few failures). Classes come in descending order, the 1s of a binary
    task first: the order the fine-tuning drew them in before this was shared, so its weights stay."""
    if len(y) == 0:
        raise DatasetError("no labelled windows to draw a batch from")
    if not balanced:
        return rng.choice(len(y), min(size, len(y)), replace=False)
    classes = [np.flatnonzero(y == c) for c in np.unique(y)[::-1]]
    share = max(1, size // len(classes))
    return np.concatenate([rng.choice(c, share, replace=len(c) < share) for c in classes])


def _trajectory(trajectory: np.ndarray) -> np.ndarray:
    t = np.asarray(trajectory, dtype=np.float32)
    if t.ndim != 2 or len(t) == 0:
        raise DatasetError(f"a trajectory must have shape (T, F) with T >= 1; got {np.shape(trajectory)}")
    return t


def sliding_windows(trajectory: np.ndarray, window: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """Windows of ``window`` samples every ``stride`` samples, each ending at a sample of ``trajectory``.

    Returns (windows (N, window, F), ends (N,)): ``ends[i]`` is the index of the
    last sample of window i. The last sample always ends a window, so the
    action's end is judged; samples before the start repeat the first one.
    """
    t = _trajectory(trajectory)
    if window < 1 or stride < 1:
        raise DatasetError(f"window and stride must be >= 1; got window {window}, stride {stride}")
    padded = np.concatenate([np.repeat(t[:1], window - 1, axis=0), t])
    ends = np.arange(len(t) - 1, -1, -stride)[::-1]
    views = np.lib.stride_tricks.sliding_window_view(padded, window, axis=0)  # (T, F, window)
    return np.ascontiguousarray(views[ends].transpose(0, 2, 1)), ends


def phase_of(ends: np.ndarray, length: int) -> np.ndarray:
    """The phase (index into :data:`PHASES`) of samples ``ends`` of an action ``length`` samples long."""
    return np.minimum(np.asarray(ends) * len(PHASES) // length, len(PHASES) - 1).astype(np.int64)


def phase_windows(trajectory: np.ndarray, window: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """One action's trajectory (T, F) as windows with their phases: (windows (N, window, F), phase (N,)).

    This is the seed's construction for Reptile and fine-tuning: the action's
    trajectory cut into start, middle and end thirds, each window belonging to
    the third its last sample lies in.
    """
    x, ends = sliding_windows(trajectory, window, stride)
    return x, phase_of(ends, len(trajectory))


def last_window(samples: Iterable[np.ndarray], window: int) -> np.ndarray:
    """(1, window, F): the last window of the trajectory ``samples`` (each (F,)) as
    :func:`sliding_windows` cuts it, from its last ``window`` samples only (the same window:
    padding reaches back to the first sample only when there are fewer)."""
    tail = np.stack(list(samples)[-window:])
    return sliding_windows(tail, window, window)[0]
