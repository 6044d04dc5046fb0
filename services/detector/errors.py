"""The detector's errors: each names the input that was wrong and what would have been valid.

They reach users through ``rtamp detector ...`` and the service's health, so a
message must let someone fix the data or the checkpoint without reading code.
"""

from __future__ import annotations

from common.errors import RtampError

__all__ = ["CheckpointError", "DatasetError", "DetectorError"]


class DetectorError(RtampError):
    """Root of the detector's errors."""


class DatasetError(DetectorError):
    """Windows, labels or trajectories have the wrong shape, type or values; the message names the array."""


class CheckpointError(DetectorError):
    """A checkpoint cannot be read, or does not fit what the caller expects; the message says what differs."""
