"""Recordings: MCAP that Foxglove opens, written by the recorder and read back by replay.

The format lives here, not in the recorder, because the recorder writes it and
the command line (``rtamp replay``, ``rtamp recording info``, ``rtamp log
recover``) reads it.
"""

from common.recording.errors import RecordingError, ViewError
from common.recording.parts import part_path, parts
from common.recording.reader import Recorded, Recording
from common.recording.recover import Recovered, recover
from common.recording.replay import replay, topic_filter
from common.recording.schema import json_schema
from common.recording.writer import McapLog

__all__ = [
    "McapLog",
    "Recorded",
    "Recording",
    "RecordingError",
    "Recovered",
    "ViewError",
    "json_schema",
    "part_path",
    "parts",
    "recover",
    "replay",
    "topic_filter",
]
