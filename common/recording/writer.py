"""An MCAP recording being written: a JSON channel per key expression, plus Foxglove's views.

Written with the Foxglove SDK's MCAP writer (zstd chunks) on a context of the
file's own, so nothing else in the process logs into it; with a live context
(a WebSocket server's) every message is logged there too, and
:meth:`McapLog.resend` sends a late viewer the latest views there only
(:mod:`common.recording.sinks` says why two contexts).
:meth:`McapLog.flush` closes the current chunk and flushes the file: whatever
was flushed survives the writer being killed, which is how the recorder bounds
what a crash loses. :meth:`McapLog.rotate` finishes the file and goes on in
the next part (named by :mod:`common.recording.parts`).
"""

from __future__ import annotations

import threading
from pathlib import Path

import foxglove
import msgspec
from foxglove.mcap import MCAPCompression, MCAPWriteOptions, MCAPWriter

from common import codec
from common.recording.channels import KEY, MESSAGE_ENCODING, RECORDING_METADATA, SCHEMA_ENCODING, TYPE
from common.recording.errors import RecordingError, ViewError
from common.recording.parts import part_path
from common.recording.schema import json_schema_bytes
from common.recording.sinks import Outlet, Sinks
from common.recording.views import RobotViews
from common.recording.writing import WriteLock
from common.topics import ROOT

__all__ = ["DEFAULT_VIEW_RATE_HZ", "PART", "McapLog"]

DEFAULT_VIEW_RATE_HZ = 30.0
"""Frames a second the 3D panel gets; enough to watch, and a fraction of what the twin publishes."""
PART = "part"
"""Metadata field that numbers the files of a rotated recording, from 0."""

_Route = tuple[Outlet, RobotViews]


class McapLog:
    """Write wire messages into ``path`` (and its later parts) as MCAP that Foxglove opens; thread-safe.

    ``chunk_size`` (bytes, uncompressed) bounds a chunk between flushes;
    ``metadata`` lands in a ``rtamp.recording`` metadata record at the start of
    every part, with the part's number added; ``view_rate_hz`` caps the derived
    frames (0: one per observed state); ``live`` is the context of a live
    server, to log everything on as well.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_size: int = 1 << 20,
        metadata: dict[str, str] | None = None,
        view_rate_hz: float = DEFAULT_VIEW_RATE_HZ,
        live: foxglove.Context | None = None,
    ):
        self.first = self.path = Path(path)
        self.part = 0
        self._sinks = Sinks(live)
        self._options = MCAPWriteOptions(
            compression=MCAPCompression.Zstd, chunk_size=chunk_size, compression_threads=0
        )
        self._metadata = dict(metadata or {})
        self._view_rate_hz = view_rate_hz
        self._lock = threading.Lock()
        self._routes: dict[tuple[str, type], _Route] = {}
        self._views: dict[str, RobotViews] = {}
        self._writer, self._held = self._open(self.path, 0)

    def __enter__(self) -> McapLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write(self, key: str, msg: msgspec.Struct, log_time_ns: int) -> None:
        """Log ``msg`` as received on ``key`` at ``log_time_ns`` (wall clock, ns since the epoch)."""
        with self._lock:
            route = self._routes.get((key, type(msg))) or self._route(key, type(msg))
            route[0].log(codec.encode_json(msg), log_time_ns)
            try:
                route[1].show(msg, log_time_ns)
            except Exception as err:  # a message the views cannot draw is still recorded
                name = type(msg).__name__
                raise ViewError(f"the 3D view cannot show the {name} on {key}: {err!r}") from err

    def resend(self, topic: str) -> None:
        """Send the live server the latest message of the 3D view on ``topic`` again, not the file.

        For a viewer that just subscribed to it: the views are sent when they
        change, which may be never while it watches. Under the write lock, so
        what is re-sent is never older than what the viewer gets next.
        """
        with self._lock:
            self._sinks.resend(topic)

    def flush(self) -> None:
        """End the current chunk and flush it to disk (what a kill can no longer lose)."""
        with self._lock:
            self._writer.flush()

    def rotate(self) -> Path:
        """Finish the current file (summary and all) and go on in the next part; returns its path.

        The next file is opened before the current one is closed, under the lock
        every write takes, so no message falls between them. The SDK writes each
        channel's schema and channel record into a file with its first message
        there, so every part stands alone; the views start over in it too.
        """
        with self._lock:
            path = part_path(self.first, self.part + 1)
            writer, held = self._open(path, self.part + 1)
            self._close()
            self._writer, self._held, self.path, self.part = writer, held, path, self.part + 1
            for views in self._views.values():
                views.restart()
        return path

    def size_bytes(self) -> int:
        """Bytes of the current part on disk: everything up to the last flush, compressed."""
        return self.path.stat().st_size

    def close(self) -> None:
        """Write the summary and close the file; safe to call twice."""
        with self._lock:
            self._close()

    def _open(self, path: Path, part: int) -> tuple[MCAPWriter, WriteLock]:
        """The part's writer, and the lock that tells readers it is being written
        (:mod:`common.recording.writing`)."""
        try:
            writer = foxglove.open_mcap(path, context=self._sinks.file, writer_options=self._options)
        except Exception as err:  # the SDK raises its own error types for I/O problems
            raise RecordingError(f"cannot create recording {path}: {err}") from err
        try:
            held = WriteLock(path)
            if self._metadata:
                writer.write_metadata(RECORDING_METADATA, {**self._metadata, PART: str(part)})
        except Exception as err:  # the SDK's metadata write raises its own error types too
            writer.close()
            raise RecordingError(f"cannot start recording {path}: {err}") from err
        return writer, held

    def _close(self) -> None:
        self._writer.close()
        self._held.release()

    def _route(self, key: str, type_: type[msgspec.Struct]) -> _Route:
        """The channel and views of a key and type not seen before (a key may change type)."""
        parts = key.split("/")
        if len(parts) < 3 or parts[0] != ROOT:
            raise RecordingError(f"cannot record {key!r}: keys are {ROOT}/<robot>/<service>/<topic>")
        robot = parts[1]
        if robot not in self._views:
            self._views[robot] = RobotViews(self._sinks, robot, self._view_rate_hz)
        route = self._routes[(key, type_)] = (self._channel(key, type_), self._views[robot])
        return route

    def _channel(self, key: str, type_: type[msgspec.Struct]) -> Outlet:
        name = type_.__name__
        schema = foxglove.Schema(name=name, encoding=SCHEMA_ENCODING, data=json_schema_bytes(type_))
        return self._sinks.outlet(
            key, schema=schema, message_encoding=MESSAGE_ENCODING, metadata={KEY: key, TYPE: name}
        )
