"""Service lifecycle: health, reported by every process on its health queryable and topic."""

from __future__ import annotations

from typing import Literal

import msgspec

from common.messages.base import Finite, Header

__all__ = ["Health"]


class Health(msgspec.Struct, frozen=True):
    """``starting`` until set-up is done, then ``ready``; ``degraded`` says why in ``reason``.

    ``uptime_s`` counts from the process's start (its interpreter's, imports included); ``ready_s`` is
    how long it took to become ready, 0 while it is starting, so ``rtamp up`` can say where a start's
    time went. ``counters`` carries what the process counts (e.g. ``decode_errors``), so ``rtamp
    status`` can show a service that drops bad payloads; ``rejected`` counts the samples it did not
    handle, per key and reason (``does not decode``, ``wrong type``, ``not catalogued``, ...).
    """

    header: Header
    service: str
    state: Literal["starting", "ready", "degraded"]
    reason: str = ""
    pid: int = 0
    version: str = ""
    uptime_s: Finite = 0.0
    ready_s: Finite = 0.0
    counters: dict[str, int] = {}
    rejected: dict[str, dict[str, int]] = {}
