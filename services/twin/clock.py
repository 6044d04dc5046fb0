"""The twin's two clock modes: free-running at a real-time factor, and lockstep.

In lockstep the twin publishes the observed state of tick ``t`` and advances
only when every clocked service has acknowledged ``t`` with a tick-ack, so a
run gives the same result on an idle machine and on a loaded one, and goes as
fast as the slowest service allows. Free-running paces sim time against the
wall clock and, when it falls behind (a slow machine), does not try to catch
up in a burst: it re-anchors and reports how far it had slipped.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterable

__all__ = ["Lockstep", "Pacer"]


class Lockstep:
    """Tick-acks of the clocked services; :meth:`wait` blocks until all have acked a tick."""

    def __init__(self, services: Iterable[str]) -> None:
        self._acked = dict.fromkeys(services, -1)
        self._expected = -1
        self._cond = threading.Condition()

    @property
    def services(self) -> tuple[str, ...]:
        return tuple(self._acked)

    def expect(self, stamp_ns: int) -> None:
        """Tick ``stamp_ns`` is about to be published: acks up to it count from now on.

        An ack of a later tick is one left over from before a :meth:`restart` (a service acking a
        re-sent tick twice, the second after the reset): counted, it would mark the service as having
        acked the new episode's ticks up to that stamp, and the twin would run on without it."""
        with self._cond:
            self._expected = stamp_ns

    def ack(self, service: str, stamp_ns: int) -> None:
        with self._cond:
            if service in self._acked and self._acked[service] < stamp_ns <= self._expected:
                self._acked[service] = stamp_ns
                self._cond.notify_all()

    def missing(self, stamp_ns: int) -> list[str]:
        """Services that have not yet acknowledged tick ``stamp_ns``."""
        with self._cond:
            return [s for s, acked in self._acked.items() if acked < stamp_ns]

    def wait(self, stamp_ns: int, timeout_s: float) -> list[str]:
        """Wait up to ``timeout_s`` for every ack of ``stamp_ns``; return who is still missing."""
        with self._cond:
            self._cond.wait_for(lambda: all(a >= stamp_ns for a in self._acked.values()), timeout_s)
        return self.missing(stamp_ns)

    def restart(self) -> None:
        """A new episode starts its clock at zero again: forget the acks of the old one."""
        with self._cond:
            self._acked = dict.fromkeys(self._acked, -1)
            self._expected = -1


class Pacer:
    """Holds sim time to ``rtf`` times the wall clock."""

    MAX_LAG_S = 0.25
    """Further behind than this, the pacer re-anchors instead of running flat out to catch up."""

    def __init__(self, rtf: float) -> None:
        self._rtf = rtf
        self._anchor_wall = time.monotonic()
        self._anchor_sim_ns = 0
        self.slips = 0

    def restart(self, sim_ns: int = 0) -> None:
        self._anchor_wall, self._anchor_sim_ns = time.monotonic(), sim_ns

    def wait_until(self, sim_ns: int, stop: threading.Event) -> None:
        """Sleep until the wall time that sim time ``sim_ns`` corresponds to (or ``stop``)."""
        due = self._anchor_wall + (sim_ns - self._anchor_sim_ns) / 1e9 / self._rtf
        ahead = due - time.monotonic()
        if ahead > 0:
            stop.wait(ahead)
        elif -ahead > self.MAX_LAG_S:
            self.slips += 1
            self.restart(sim_ns)
