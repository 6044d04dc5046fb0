"""Whether a recording is complete, still being written, or was cut short.

A file without MCAP's footer is either still being written or was cut short (its recorder killed), and
its bytes cannot tell which. So the writer holds an exclusive ``flock(2)`` on each file for as long as
it writes it: a reader that cannot take a shared one knows a writer is at work, and since the kernel
drops the lock when the writer's process ends, however it ends, a cut file is never taken for one in
progress.
"""

from __future__ import annotations

import fcntl
from pathlib import Path
from typing import Literal

from mcap.writer import MCAP0_MAGIC

__all__ = ["State", "WriteLock", "being_written", "head_problem", "state_of"]

State = Literal["complete", "being written", "cut short", "empty", "not MCAP"]


class WriteLock:
    """The writer's lock on ``path``, held until :meth:`release`. Taken waiting: a reader holds its
    shared lock only while it looks (microseconds). Between the file's creation and this lock a reader
    would call the new part cut short: a moment as long as the lock takes."""

    def __init__(self, path: Path) -> None:
        self._file = path.open("rb")
        try:
            fcntl.flock(self._file, fcntl.LOCK_EX)
        except OSError:
            self._file.close()
            raise

    def release(self) -> None:
        self._file.close()


def being_written(path: Path) -> bool:
    """Whether a writer holds ``path``'s lock now."""
    with path.open("rb") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(f, fcntl.LOCK_UN)
    return False


def state_of(path: Path) -> State:
    """``complete`` once the file ends with MCAP's closing magic; ``empty`` or ``not MCAP`` as
    :func:`head_problem` says; else whether its writer still runs."""
    with path.open("rb") as f:
        problem = _head_problem(f.read(len(MCAP0_MAGIC)))
        size = f.seek(0, 2)
        f.seek(max(size - len(MCAP0_MAGIC), 0))
        ends_closed = size > 2 * len(MCAP0_MAGIC) and f.read() == MCAP0_MAGIC
    if problem is not None:
        return problem
    if ends_closed:
        return "complete"
    return "being written" if being_written(path) else "cut short"


def head_problem(path: Path) -> Literal["empty", "not MCAP"] | None:
    """What makes ``path`` no recording from its first bytes, or None: a file cut inside MCAP's magic
    is a recording killed as it began (read as empty and cut short)."""
    with path.open("rb") as f:
        return _head_problem(f.read(len(MCAP0_MAGIC)))


def _head_problem(head: bytes) -> Literal["empty", "not MCAP"] | None:
    if not head:
        return "empty"
    return None if MCAP0_MAGIC.startswith(head) else "not MCAP"
