"""Reading a recording back: its recorded messages in file order, even from a killed recorder.

A recorder that was killed leaves no summary and an unfinished last chunk, so
the file is read as a stream (no seeking on the summary) and reading stops
quietly at the first record that is cut off; :attr:`Recording.truncated` says
it happened. Only channels the recorder wrote from the bus are yielded, not the
ones it derived for Foxglove.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NamedTuple

import msgspec
from mcap.records import Channel, Message, Metadata

from common import codec
from common.recording.channels import KEY, RECORDING_METADATA, TYPE
from common.recording.errors import NotARecording
from common.recording.records import McapRecords
from common.recording.writing import head_problem

__all__ = ["Recorded", "Recording"]


class Recorded(NamedTuple):
    """One recorded message: the key it travelled on, its type, when it was logged, its JSON."""

    key: str
    type_name: str
    log_time_ns: int
    data: bytes

    def message(self) -> msgspec.Struct:
        """Decode into the registered Struct, with the wire's validation."""
        return codec.decode_json(self.data, codec.message_type(self.type_name))

    def msgpack(self) -> bytes:
        """The message as it travels on the bus (what replay publishes)."""
        return codec.encode(self.message())


class Recording:
    """An MCAP file written by the recorder, read as a stream."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        _check_is_mcap(self.path)
        self.truncated = False
        self.metadata: dict[str, str] = {}

    def messages(self, select: Callable[[str], bool] | None = None) -> Iterator[Recorded]:
        """Recorded messages in file order, of the keys ``select`` accepts (all by default)."""
        channels: dict[int, tuple[str, str]] = {}
        with self.path.open("rb") as stream:
            records = McapRecords(stream, str(self.path))
            for record in records:
                if isinstance(record, Channel) and KEY in record.metadata:
                    channels[record.id] = (record.metadata[KEY], record.metadata[TYPE])
                elif isinstance(record, Metadata) and record.name == RECORDING_METADATA:
                    self.metadata = dict(record.metadata)
                elif isinstance(record, Message) and record.channel_id in channels:
                    key, type_name = channels[record.channel_id]
                    if select is None or select(key):
                        yield Recorded(key, type_name, record.log_time, bytes(record.data))
            self.truncated = records.truncated


def _check_is_mcap(path: Path) -> None:
    """Refuse at once what cannot be a recording (before a replay joins the bus for it)."""
    if not path.is_file():
        raise NotARecording(f"no recording at {path}" + (" (a directory)" if path.is_dir() else ""))
    problem = head_problem(path)
    if problem == "empty":
        raise NotARecording(f"{path} is empty: not a recording (a recorder writes MCAP's magic first)")
    if problem == "not MCAP":
        raise NotARecording(f"{path} is not an MCAP file (it does not start with MCAP's magic bytes)")
