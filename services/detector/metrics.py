"""How well a failure detector judges executions: the binary metrics of ``rtamp detector eval``.

The positive class is FAILURE (what a failure detector must find): precision is the share of flagged
executions that really failed, recall the share of failures flagged. ``f1_success`` is the F1 with
success as the positive class, for comparison with the seed's figures. AUROC is computed from the
failure probability with the rank formula (Mann-Whitney U, ties counted half), so it needs no sklearn.
A metric whose denominator is zero (no failures in the data, none flagged) is None, not a made-up 0 or 1.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from services.detector.errors import DatasetError

__all__ = ["auroc", "binary_metrics", "f1"]


def _check(failed: np.ndarray, other: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    failed, other = np.asarray(failed), np.asarray(other)
    if failed.ndim != 1 or other.shape != failed.shape:
        got = f"{failed.shape} and {other.shape}"
        raise DatasetError(f"failed and {name} must be 1-D of one length; got {got}")
    if failed.dtype != bool:
        raise DatasetError(f"failed must be booleans (True = the execution failed); got dtype {failed.dtype}")
    return failed, other


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def f1(tp: int, fp: int, fn: int) -> float | None:
    """2 tp / (2 tp + fp + fn): the harmonic mean of precision and recall, None when nothing was
    positive nor flagged (0 when failures were all missed, or only false alarms were raised)."""
    return _ratio(2 * tp, 2 * tp + fp + fn)


def auroc(failed: np.ndarray, p_failure: np.ndarray) -> float | None:
    """The chance that a failed execution scores a higher failure probability than a successful one
    (ties count half); None without both classes."""
    failed, score = _check(failed, p_failure, "p_failure")
    positives, negatives = int(failed.sum()), int((~failed).sum())
    if not positives or not negatives:
        return None
    _, inverse, counts = np.unique(score.astype(float), return_inverse=True, return_counts=True)
    ranks = (np.cumsum(counts) - (counts - 1) / 2)[inverse]  # 1-based, a tie's ranks averaged
    u = ranks[failed].sum() - positives * (positives + 1) / 2
    return float(u / (positives * negatives))


def binary_metrics(failed: np.ndarray, p_failure: np.ndarray, threshold: float = 0.5) -> dict[str, Any]:
    """Accuracy, precision, recall, F1 (failure positive), f1_success, AUROC, n and failures of a detector
    whose failure probabilities ``p_failure`` are judged against the truth ``failed``; flagged when
    ``p_failure > threshold`` (more likely failed than not)."""
    failed, p = _check(failed, p_failure, "p_failure")
    flagged = p.astype(float) > threshold
    tp, fp = int((flagged & failed).sum()), int((flagged & ~failed).sum())
    fn, tn = int((~flagged & failed).sum()), int((~flagged & ~failed).sum())
    return {
        "accuracy": _ratio(tp + tn, len(failed)),
        "precision": _ratio(tp, tp + fp),
        "recall": _ratio(tp, tp + fn),
        "f1": f1(tp, fp, fn),
        "f1_success": f1(tn, fn, fp),
        "auroc": auroc(failed, p),
        "n": len(failed),
        "failures": int(failed.sum()),
    }
