"""What the Detect Model reads of an execution: each sample's state vector and where its object has gone
since the execution began.

A window ends where the detector judges and looks back ``window`` samples (2 s at 100 Hz), so what
happened earlier in a long execution is not in it: a move that knocked its object over 3 s before its
end shows a still object at the end, the same as a move past one that always lay there. The baseline
sees it (its ``pushed`` check compares the execution's first and last samples) and the window did not:
most of the learned models' missed moves were such pushes. So every sample of an execution also carries
its object's displacement from the execution's first sample (``object_from_start.x/y/z``, world, m) and
that distance's logarithm (``object_from_start.log_distance``, as the relation features take theirs:
:data:`~.features.LOG_FLOOR`); all 0 where the object is not observed at either sample, or where
the state vector has no object (``object.present`` and ``object.x/y/z``: a test's). The Action
Model reads the state vectors alone: it segments trajectories whose executions it has yet to find.

Every path to the Detect Model goes through :func:`execution_inputs`: training and evaluation on an
execution's samples (:mod:`.examples`), the service on the samples of the execution running
(:mod:`.judge`), which keeps its first sample for it.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache

import numpy as np

from services.detector.errors import DatasetError
from services.detector.features import LOG_FLOOR

__all__ = ["FROM_START", "detect_names", "execution_inputs", "state_names"]

FROM_START = (
    "object_from_start.x",
    "object_from_start.y",
    "object_from_start.z",
    "object_from_start.log_distance",
)
"""The inputs each sample of an execution gets after its state vector's."""
_OBJECT = ("object.present", "object.x", "object.y", "object.z")


def detect_names(state: Sequence[str]) -> tuple[str, ...]:
    """The Detect Model's input names for state vectors named ``state``."""
    return (*state, *FROM_START)


def state_names(detect: Sequence[str]) -> tuple[str, ...] | None:
    """The state vector's names in a Detect Model's ``detect`` input names; None for names without the
    execution inputs after them (a model trained before them)."""
    detect = tuple(detect)
    return detect[: -len(FROM_START)] if detect[-len(FROM_START) :] == FROM_START else None


def execution_inputs(
    samples: np.ndarray, state: Sequence[str], first: np.ndarray | None = None
) -> np.ndarray:
    """(T, F + 4) float32: ``samples`` (T, F), state vectors named ``state``, each followed by its
    object's displacement from ``first`` (F,), the execution's first sample (``samples[0]`` when None:
    the samples are the whole execution)."""
    samples = np.asarray(samples, dtype=np.float32)
    if samples.ndim != 2 or samples.shape[1] != len(state) or len(samples) == 0:
        raise DatasetError(
            f"an execution's samples must have shape (T >= 1, {len(state)}); got {samples.shape}"
        )
    index = _object_index(tuple(state))
    if index is None:
        return np.concatenate([samples, np.zeros((len(samples), len(FROM_START)), np.float32)], axis=1)
    start = samples[0] if first is None else np.asarray(first, dtype=np.float32)
    seen = (samples[:, index[0]] > 0) & (start[index[0]] > 0)
    moved = np.where(seen[:, None], samples[:, index[1:]] - start[index[1:]], 0.0)
    log_distance = seen * np.log(np.linalg.norm(moved, axis=1) + LOG_FLOOR)
    return np.concatenate([samples, moved, log_distance[:, None]], axis=1).astype(np.float32)


@cache
def _object_index(state: tuple[str, ...]) -> list[int] | None:
    """Where the object's presence and position are in ``state`` (once per state vector: the service
    asks at every verdict)."""
    if not all(name in state for name in _OBJECT):
        return None
    return [state.index(name) for name in _OBJECT]
