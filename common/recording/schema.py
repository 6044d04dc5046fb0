"""JSON Schemas of the wire types, in the shape Foxglove needs for an MCAP channel.

``msgspec.json.schema`` answers ``{"$ref": "#/$defs/T", "$defs": {...}}``; a
channel schema must itself be the object (``"type": "object"`` at the top), so
the referenced definition is lifted to the root and keeps ``$defs`` beside it
for the types it refers to. The result needs no other document to resolve.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import msgspec

__all__ = ["JSON_SCHEMA_DIALECT", "json_schema", "json_schema_bytes"]

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
"""msgspec writes draft 2020-12 (``prefixItems`` for array-like Structs)."""


def json_schema(type_: type[msgspec.Struct]) -> dict[str, Any]:
    """A self-contained JSON Schema whose root describes ``type_`` (an object)."""
    generated = msgspec.json.schema(type_)
    defs = generated.get("$defs", {})
    root = defs.get(type_.__name__)
    if root is None or root.get("type") != "object":
        raise TypeError(f"{type_.__name__} is not a Struct encoded as a JSON object; it cannot be a channel")
    return {"$schema": JSON_SCHEMA_DIALECT, **root, "$defs": defs}


@cache
def json_schema_bytes(type_: type[msgspec.Struct]) -> bytes:
    """:func:`json_schema` as UTF-8 JSON, computed once per type (every channel of it shares it)."""
    return msgspec.json.encode(json_schema(type_))
