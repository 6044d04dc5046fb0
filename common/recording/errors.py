"""The recording branch of the project's exception tree."""

from __future__ import annotations

from common.errors import InputError, RtampError

__all__ = ["NotARecording", "RecordingError", "ViewError"]


class RecordingError(RtampError):
    """A recording cannot be written or read; the message names the file and why."""


class ViewError(RecordingError):
    """One message the derived 3D views cannot show; it is in the recording all the same."""


class NotARecording(RecordingError, InputError):
    """A file handed in as a recording is none: missing, empty, or not MCAP."""
