"""The statistics a campaign report quotes: Wilson intervals for rates, medians and p95s for times."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["Z95", "describe", "wilson"]

Z95 = 1.959963984540054
"""The two-sided 95% normal quantile."""


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """The Wilson score interval of a rate (sound at the small n and the 0 and 1 rates a campaign
    gives, where the normal approximation is not); None for no trial."""
    if n <= 0:
        return None
    if not 0 <= successes <= n:
        raise ValueError(f"{successes} successes out of {n} trials")
    p = successes / n
    denominator = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


def describe(values: Sequence[float]) -> dict[str, Any]:
    """``n``, ``median``, ``p95``, ``min``, ``max`` (None for no value), rounded to the microsecond."""
    if not values:
        return {"n": 0, "median": None, "p95": None, "min": None, "max": None}
    a = np.asarray(values, dtype=float)
    figures = (np.median(a), np.percentile(a, 95), a.min(), a.max())
    return {
        "n": len(a),
        **{k: round(float(v), 6) for k, v in zip(("median", "p95", "min", "max"), figures, strict=True)},
    }
