"""Retention: a directory of recordings kept under a size and an age, the oldest deleted first.

Only recordings are ever deleted: regular ``*.mcap`` files directly in the
directory that open with the ``rtamp.recording`` metadata record, as every
part the recorder writes does (and a copy ``rtamp log recover`` made of one),
so another tool's MCAP, or any other file, is left alone. The part being
written is never deleted, nor any file another writer holds
(:mod:`common.recording.writing`: another recorder's current part). A file's
age is the time since it was last written (its mtime: for a finished part,
when it was finished), and "oldest" means least recently written. Each
deletion is logged with the file's size and age, so nothing vanishes unseen.
"""

from __future__ import annotations

import logging
import stat
import struct
from pathlib import Path
from typing import NamedTuple

from mcap.records import Header, Metadata

from common.recording.channels import RECORDING_METADATA
from common.recording.errors import RecordingError
from common.recording.parts import SUFFIX
from common.recording.records import McapRecords
from common.recording.writing import being_written

__all__ = ["Deleted", "is_recording", "prune"]

log = logging.getLogger(__name__)


class Deleted(NamedTuple):
    """A recording retention deleted: where it was, how big and how old, and which bound it broke."""

    path: Path
    size_bytes: int
    age_s: float
    why: str


class _File(NamedTuple):
    path: Path
    size_bytes: int
    mtime_s: float


def is_recording(path: Path) -> bool:
    """Whether ``path`` is an MCAP file that opens with ``rtamp.recording`` metadata (read: a few records).

    A file that cannot be read that far, damaged however it is, is not one that
    can be told to be a recording, so it is not.
    """
    try:
        with path.open("rb") as stream:
            for record in McapRecords(stream, str(path)):
                if not isinstance(record, Header):
                    return isinstance(record, Metadata) and record.name == RECORDING_METADATA
    except (OSError, RecordingError, ValueError, struct.error):
        return False
    return False


def _recordings(directory: Path, current: Path) -> list[_File]:
    """The recordings in ``directory`` but ``current``, least recently written first."""
    try:
        entries = list(directory.iterdir())
    except OSError as err:
        raise RecordingError(f"cannot list the recordings in {directory}: {err.strerror}") from None
    current = current.resolve()
    found = []
    for path in entries:
        if path.suffix != SUFFIX or path.resolve() == current:
            continue
        try:
            info = path.lstat()  # a symlink is not followed: what it points at is not in the directory
        except FileNotFoundError:
            continue
        if stat.S_ISREG(info.st_mode) and is_recording(path) and not being_written(path):
            found.append(_File(path, info.st_size, info.st_mtime))
    return sorted(found, key=lambda f: (f.mtime_s, f.path.name))


def _oldest_beyond(files: list[_File], room: float) -> list[_File]:
    """The fewest of ``files`` (oldest first) whose deletion leaves the rest within ``room`` bytes."""
    total = sum(f.size_bytes for f in files)
    over: list[_File] = []
    for file in files:
        if total <= room:
            break
        over.append(file)
        total -= file.size_bytes
    return over


def _delete(files: list[_File], now_s: float, why: str) -> list[Deleted]:
    """Delete ``files``, logging each; one that cannot be deleted is logged as an error and kept."""
    deleted = []
    for file in files:
        try:
            file.path.unlink()
        except OSError as err:
            log.error("cannot delete old recording %s (%s): %s", file.path, why, err.strerror)
            continue
        age_s = now_s - file.mtime_s
        log.info(
            "deleted recording %s (%.3f MB, last written %.2f h ago): %s",
            file.path,
            file.size_bytes / 1e6,
            age_s / 3600,
            why,
        )
        deleted.append(Deleted(file.path, file.size_bytes, age_s, why))
    return deleted


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


def prune(
    directory: Path,
    *,
    current: Path,
    keep_bytes: float,
    keep_age_s: float,
    reserve_bytes: float,
    now_s: float,
) -> list[Deleted]:
    """Delete the recordings in ``directory`` older than ``keep_age_s``, then the oldest until they fit.

    They fit when, with room for the part being written (``current``) to grow
    to ``reserve_bytes`` (or its present size, if more), they stay within
    ``keep_bytes``: until that part passes ``reserve_bytes`` the directory
    holds no more than ``keep_bytes``. A bound of 0 is no bound. ``now_s`` is
    the wall time ages are measured against (seconds since the epoch).
    Returns what was deleted, oldest first.
    """
    files = _recordings(directory, current)
    deleted: list[Deleted] = []
    if keep_age_s > 0:
        old = [f for f in files if now_s - f.mtime_s > keep_age_s]
        deleted += _delete(old, now_s, f"older than {keep_age_s / 86400:g} days")
        files = [f for f in files if f not in old]
    if keep_bytes > 0:
        room = keep_bytes - max(reserve_bytes, _size(current))
        why = f"the recordings in {directory} would pass {keep_bytes / 1e6:g} MB"
        deleted += _delete(_oldest_beyond(files, room), now_s, why)
    return deleted
