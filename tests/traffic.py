"""What an integration test watches on the bus: every message of some topics, in arrival order, per
message type, under one condition the test waits on (callbacks append; the test reads under the lock)."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable

import msgspec

from common.bus import Bus
from common.topics import Topic

__all__ = ["Traffic"]


class Traffic:
    """``got[type]``: the messages of that type so far; :meth:`wait` for a predicate over them."""

    def __init__(self, bus: Bus, topics: Iterable[Topic], timeout_s: float) -> None:
        self.cond = threading.Condition()
        self.timeout_s = timeout_s
        self.got: dict[type, list] = {}
        self._bus = bus
        self._subs = [bus.subscribe(t, self._into(self.got.setdefault(t.type, []))) for t in topics]

    def close(self) -> None:
        """Stop watching (on a session that serves several tests, so their watchers do not pile up)."""
        for sub in self._subs:
            self._bus.undeclare(sub)
        self._subs = []

    def _into(self, into: list) -> Callable[[msgspec.Struct], None]:
        def add(msg: msgspec.Struct) -> None:
            with self.cond:
                into.append(msg)
                self.cond.notify_all()

        return add

    def wait(self, predicate: Callable[[], object], what: str = "", timeout: float | None = None) -> object:
        """The predicate's first true value, or a failed assertion naming ``what`` after ``timeout`` s."""
        timeout = self.timeout_s if timeout is None else timeout
        with self.cond:
            found = self.cond.wait_for(predicate, timeout)
        assert found, f"timed out after {timeout} s waiting for {what or predicate}"
        return found
