"""Encoding and decoding of wire messages: msgpack on the bus, JSON in logs.

Decoders are cached per type (building one is far costlier than using it).
Every decode validates: types, constraints, and finiteness of every float.
Encoding refuses non-finite numbers too, because a NaN that leaves a process is
a NaN some other process has to explain. A full validating decode on every
publish would double the cost of the hot path, so encoding scans the msgpack
bytes for the one pattern a non-finite float64 can have (marker 0xcb, then an
all-ones exponent) and only on a hit decodes, which names the field or, for a
byte pattern that merely looks alike, lets the message through.
"""

from __future__ import annotations

import re
from functools import cache
from typing import Any, TypeVar

import msgspec

from common.errors import DecodeError, UnknownTypeError
from common.messages import MESSAGE_TYPES
from common.messages.base import FLOAT_MAX

__all__ = ["decode", "decode_json", "decode_named", "encode", "encode_json", "message_type"]

T = TypeVar("T")

_BOUNDS = (f"{-FLOAT_MAX!r}", f"{FLOAT_MAX!r}", f"{-FLOAT_MAX:e}", f"{FLOAT_MAX:e}")


@cache
def _msgpack_decoder(type_: Any) -> msgspec.msgpack.Decoder:
    return msgspec.msgpack.Decoder(type_)


@cache
def _json_decoder(type_: Any) -> msgspec.json.Decoder:
    return msgspec.json.Decoder(type_)


_MSGPACK = msgspec.msgpack.Encoder()
_MAYBE_NON_FINITE = re.compile(rb"\xcb[\x7f\xff][\xf0-\xff]")
"""msgpack float64 whose exponent bits are all ones: NaN or an infinity (or a look-alike)."""
_JSON = msgspec.json.Encoder()


def _type_name(type_: Any) -> str:
    return getattr(type_, "__name__", None) or str(type_)


def _explain(err: msgspec.DecodeError, type_: Any) -> DecodeError:
    """Turn msgspec's message into one that names the type and says 'non-finite' plainly."""
    text = str(err)
    if any(bound in text for bound in _BOUNDS):
        where = text.rsplit(" - at ", 1)[-1] if " - at " in text else "`$`"
        text = f"non-finite number (NaN or infinity) at {where}; every float must be finite"
    return DecodeError(f"cannot decode {_type_name(type_)}: {text}")


def message_type(name: str) -> type[msgspec.Struct]:
    """The registered Struct for a type name, or an error listing what exists."""
    try:
        return MESSAGE_TYPES[name]
    except KeyError:
        known = ", ".join(sorted(MESSAGE_TYPES))
        raise UnknownTypeError(f"unknown message type {name!r}; known types: {known}") from None


def decode(data: bytes | memoryview, type_: type[T]) -> T:
    """Decode msgpack ``data`` as ``type_``, raising :class:`DecodeError` with the path."""
    try:
        return _msgpack_decoder(type_).decode(data)
    except msgspec.DecodeError as err:
        raise _explain(err, type_) from None


def decode_named(data: bytes | memoryview, name: str) -> msgspec.Struct:
    """Decode msgpack ``data`` as the registered type called ``name``."""
    return decode(data, message_type(name))


def encode(msg: msgspec.Struct, *, check: bool = True) -> bytes:
    """Encode to msgpack; with ``check``, refuse non-finite numbers, naming the field."""
    data = _MSGPACK.encode(msg)
    if check and _MAYBE_NON_FINITE.search(data):
        decode(data, type(msg))
    return data


def encode_json(msg: msgspec.Struct) -> bytes:
    """JSON for logs and tools; call on validated messages (JSON writes NaN as null)."""
    return _JSON.encode(msg)


def decode_json(data: bytes | str, type_: type[T]) -> T:
    """Decode JSON ``data`` as ``type_`` with the same validation as msgpack."""
    try:
        return _json_decoder(type_).decode(data)
    except msgspec.DecodeError as err:
        raise _explain(err, type_) from None
