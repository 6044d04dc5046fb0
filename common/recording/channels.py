"""How the recorder names what it writes, so the reader and replay can find it again.

Every recorded channel is one key expression; its metadata names the key and
the message type (the type is also the schema's name). Channels the recorder
derives for Foxglove's panels carry ``rtamp.derived`` instead and are never
replayed.
"""

from __future__ import annotations

from mcap.well_known import MessageEncoding, SchemaEncoding

__all__ = [
    "DERIVED",
    "KEY",
    "MESSAGE_ENCODING",
    "RECORDING_METADATA",
    "SCHEMA_ENCODING",
    "TYPE",
    "view_topic",
]

MESSAGE_ENCODING = MessageEncoding.JSON
SCHEMA_ENCODING = SchemaEncoding.JSONSchema
KEY = "rtamp.key"
TYPE = "rtamp.type"
DERIVED = "rtamp.derived"
RECORDING_METADATA = "rtamp.recording"
"""Name of the MCAP metadata record that says who recorded what (robot, version, start)."""


def view_topic(robot: str, view: str) -> str:
    """``/<robot>/tf``, ``/<robot>/scene``, ``/<robot>/log``: outside ``rt/`` so no key collides."""
    return f"/{robot}/{view}"
