"""Decode the Foxglove SDK's protobuf messages in a recording with the descriptors the MCAP ships.

The SDK writes each protobuf channel's schema as a ``FileDescriptorSet``; the
``protobuf`` package is not a dependency, so this reads the wire format itself
(it is small: varints, fixed 32/64-bit, length-delimited), first to learn the
field names and types from the schema, then to decode messages into dicts of
lists (a field absent from a dict holds its proto3 default).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator

Decoded = dict[str, list]

_DOUBLE, _FLOAT, _BOOL, _STRING, _MESSAGE, _BYTES = 1, 2, 8, 9, 11, 12
_FIXED = {_DOUBLE: "<d", _FLOAT: "<f", 6: "<Q", 7: "<I", 15: "<i", 16: "<q"}


def _varint(data: bytes, at: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[at]
        value |= (byte & 0x7F) << shift
        at += 1
        if not byte & 0x80:
            return value, at
        shift += 7


def _fields(data: bytes) -> Iterator[tuple[int, int, int | bytes]]:
    """``(number, wire type, value)``: an int for varints, the raw bytes otherwise."""
    at = 0
    while at < len(data):
        tag, at = _varint(data, at)
        number, wire = tag >> 3, tag & 7
        if wire == 0:
            value, at = _varint(data, at)
        elif wire == 2:
            length, at = _varint(data, at)
            value, at = data[at : at + length], at + length
        else:
            width = 8 if wire == 1 else 4
            value, at = data[at : at + width], at + width
        yield number, wire, value


def _raw(data: bytes) -> dict[int, list]:
    out: dict[int, list] = {}
    for number, _, value in _fields(data):
        out.setdefault(number, []).append(value)
    return out


class Descriptors:
    """Message types of a ``FileDescriptorSet``: full name to ``{number: (name, type, type name)}``."""

    def __init__(self, file_descriptor_set: bytes) -> None:
        self.types: dict[str, dict[int, tuple[str, int, str]]] = {}
        for file in _raw(file_descriptor_set).get(1, []):
            proto = _raw(file)
            package = proto.get(2, [b""])[0].decode()
            for message in proto.get(4, []):
                self._add(package, message)

    def _add(self, scope: str, message: bytes) -> None:
        desc = _raw(message)
        name = f"{scope}.{desc[1][0].decode()}" if scope else desc[1][0].decode()
        fields = {}
        for field in desc.get(2, []):
            f = _raw(field)
            type_name = f.get(6, [b""])[0].decode().lstrip(".")
            fields[f[3][0]] = (f[1][0].decode(), f[5][0], type_name)
        self.types[name] = fields
        for nested in desc.get(3, []):
            self._add(name, nested)

    def decode(self, type_name: str, data: bytes) -> Decoded:
        """``data`` as a ``type_name`` message: field name to its values, nested messages decoded."""
        fields = self.types[type_name]
        out: Decoded = {}
        for number, wire, value in _fields(data):
            if number not in fields:
                continue
            name, kind, nested = fields[number]
            out.setdefault(name, []).extend(self._values(kind, nested, wire, value))
        return out

    def _values(self, kind: int, nested: str, wire: int, value: int | bytes) -> list:
        if kind == _MESSAGE:
            return [self.decode(nested, value)]
        if kind == _STRING:
            return [value.decode()]
        if kind == _BYTES:
            return [value]
        if kind in _FIXED:
            fmt = _FIXED[kind]
            return [v for (v,) in struct.iter_unpack(fmt, value)]  # one value, or a packed run
        if wire == 2:  # a packed run of varints
            values, at = [], 0
            while at < len(value):
                v, at = _varint(value, at)
                values.append(v)
            return [bool(v) for v in values] if kind == _BOOL else values
        return [bool(value)] if kind == _BOOL else [value]
