"""Make a killed recorder's file whole again: a new MCAP with everything readable in it.

The recorder flushes a chunk every ``flush_period_s``; a SIGKILL leaves the
chunk after the last flush unfinished (its length still the placeholder), no
summary and no footer, which most tools refuse. Recovery streams the records
up to the cut (:class:`~common.recording.records.McapRecords`) and writes each
schema, channel, message, metadata record and attachment into a new file with
``mcap``'s writer, which ends it properly: chunk indexes, statistics, summary,
footer. Ids are assigned anew by the writer and mapped, so every message keeps
its channel and every channel its schema; repeated records (the summary
repeats schemas and channels) are copied once.
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO, NamedTuple

from mcap.records import Attachment, Channel, Header, McapRecord, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from common.recording.errors import RecordingError
from common.recording.records import McapRecords

__all__ = ["RECOVERY_METADATA", "Recovered", "recover", "recovered_path"]

RECOVERY_METADATA = "rtamp.recovery"
"""Metadata record a recovered file gains: where it came from and whether it was cut."""
_LIBRARY = "rtamp log recover"


class Recovered(NamedTuple):
    """What a recovery copied, and whether the source ended early."""

    schemas: int
    channels: int
    messages: int
    metadata: int
    attachments: int
    truncated: bool


def recovered_path(path: Path) -> Path:
    """Where ``rtamp log recover`` writes by default: ``rec.mcap`` -> ``rec.recovered.mcap``."""
    return path.with_name(f"{path.name.removesuffix('.mcap')}.recovered.mcap")


class _Copier:
    """Writes the records of one source into ``writer``, mapping ids; counts what it copied."""

    def __init__(self, out: BinaryIO) -> None:
        self._out = out
        self._writer: Writer | None = None
        self._schemas: dict[int, int] = {0: 0}
        self._channels: dict[int, int] = {}
        self.metadata = self.attachments = self.messages = 0

    def copy(self, record: McapRecord) -> None:
        writer = self._started(record)
        match record:
            case Schema() if record.id not in self._schemas:
                self._schemas[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            case Channel() if record.id not in self._channels and record.schema_id in self._schemas:
                self._channels[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, self._schemas[record.schema_id], record.metadata
                )
            case Message() if record.channel_id in self._channels:
                writer.add_message(
                    self._channels[record.channel_id],
                    record.log_time,
                    record.data,
                    record.publish_time,
                    record.sequence,
                )
                self.messages += 1
            case Metadata():
                writer.add_metadata(record.name, record.metadata)
                self.metadata += 1
            case Attachment():
                writer.add_attachment(
                    record.create_time, record.log_time, record.name, record.media_type, record.data
                )
                self.attachments += 1

    def finish(self, truncated: bool, source: Path) -> Recovered:
        writer = self._started(None)
        info = {"source": str(source), "truncated": str(truncated).lower(), "messages": str(self.messages)}
        writer.add_metadata(RECOVERY_METADATA, info)
        writer.finish()
        return Recovered(
            schemas=len(self._schemas) - 1,
            channels=len(self._channels),
            messages=self.messages,
            metadata=self.metadata,
            attachments=self.attachments,
            truncated=truncated,
        )

    def _started(self, first: McapRecord | None) -> Writer:
        """The writer, started on the first record: the source's own header if that is one."""
        if self._writer is None:
            self._writer = Writer(self._out, compression=CompressionType.ZSTD)
            if isinstance(first, Header):
                self._writer.start(first.profile, first.library or _LIBRARY)
            else:
                self._writer.start("", _LIBRARY)
        return self._writer


def recover(source: str | Path, target: str | Path, *, overwrite: bool = False) -> Recovered:
    """Copy every readable record of ``source`` into a complete MCAP at ``target``.

    Refuses to overwrite ``target`` unless ``overwrite``, and never writes over
    ``source``. Raises :class:`RecordingError` naming the file if ``source`` is
    missing or not MCAP; a target that failed half-way is removed.
    """
    source, target = Path(source), Path(target)
    if not source.is_file():
        raise RecordingError(f"no recording at {source}")
    if target.resolve() == source.resolve():
        raise RecordingError(f"cannot recover {source} onto itself; name another output")
    try:
        out = target.open("wb" if overwrite else "xb")
    except FileExistsError:
        raise RecordingError(f"{target} already exists; not overwriting it") from None
    except OSError as err:
        raise RecordingError(f"cannot create {target}: {err.strerror}") from None
    try:
        with source.open("rb") as stream, out:
            return _copy(stream, out, source)
    except BaseException:
        target.unlink(missing_ok=True)
        raise


def _copy(stream: BinaryIO, out: BinaryIO, source: Path) -> Recovered:
    copier = _Copier(out)
    records = McapRecords(stream, str(source))
    for record in records:
        copier.copy(record)
    return copier.finish(records.truncated, source)
