"""The recording branch of the project's exception tree."""

from __future__ import annotations

from common.errors import RtampError

__all__ = ["RecordingError"]


class RecordingError(RtampError):
    """A recording cannot be written or read; the message names the file and why."""
