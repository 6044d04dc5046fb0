"""The records of an MCAP stream in file order, up to the first one that is cut off.

A killed writer leaves no summary, an unfinished last chunk (its length still
the placeholder) and maybe half a record. ``mcap``'s stream reader, given short
reads, can fail in several ways past the cut (struct errors, zstd errors), so
it reads through :class:`_Exact`, which turns every short read into the one
error the reader already raises at an end of file. What came before the cut is
yielded; :attr:`McapRecords.truncated` says a cut was met.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import BinaryIO

from mcap.exceptions import EndOfFile, McapError
from mcap.records import McapRecord
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC

from common.recording.errors import NotARecording

__all__ = ["McapRecords"]


class _Exact:
    """A read-only view of a stream whose reads return exactly what was asked, or raise EndOfFile."""

    def __init__(self, stream: BinaryIO) -> None:
        self._stream = stream

    def read(self, size: int) -> bytes:
        data = self._stream.read(size)
        if len(data) < size:
            raise EndOfFile()
        return data


class McapRecords:
    """Iterate the records of ``stream`` (named ``name`` in errors); chunks come opened up."""

    def __init__(self, stream: BinaryIO, name: str) -> None:
        self._stream = stream
        self._name = name
        self.truncated = False

    def __iter__(self) -> Iterator[McapRecord]:
        self.truncated = False
        head = self._stream.read(len(MCAP0_MAGIC))
        if head != MCAP0_MAGIC:
            if not MCAP0_MAGIC.startswith(head):
                raise NotARecording(f"{self._name} is not an MCAP file")
            self.truncated = True  # cut inside the magic itself: an empty recording
            return
        try:
            yield from StreamReader(_Exact(self._stream), skip_magic=True).records  # type: ignore[arg-type]
        except McapError:
            self.truncated = True
