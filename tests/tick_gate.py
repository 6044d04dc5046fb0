"""A test's own seat in a lockstep twin's clock, so the test acts at a tick it chose.

A lockstep twin runs as fast as its clocked services ack (the plug scene's unplug takes 0.6 s of wall
time on an idle machine), so a test that waits to see a step start and then injects a fault or kills
a process races the plan: under load the plan can end first. Name the gate among the twin's
``clocked`` services and it acks every tick until :meth:`TickGate.hold_when` stops it at the first
tick its predicate holds for; the twin waits there while the test acts, and :meth:`TickGate.release`
lets it go on. What the test publishes before the release reaches the twin before the ack (one
session, one link, wire order), and the twin applies what it received before it steps.
"""

from __future__ import annotations

import threading
import uuid
from collections.abc import Callable

from common.bus import Bus
from common.messages import ObservedState, TickAck
from common.topics import OBSERVED, tick_ack_topic

__all__ = ["TickGate"]


class TickGate:
    """Acks the twin's ticks as a clocked service named :attr:`name` (unique, so the gate of an
    earlier test on the same session cannot ack for this one)."""

    def __init__(self, bus: Bus) -> None:
        self.name = f"gate{uuid.uuid4().hex[:8]}"
        self._bus = bus
        self._acks = bus.publisher(tick_ack_topic(self.name))
        self._cond = threading.Condition()
        self._when: Callable[[], bool] | None = None
        self._held: int | None = None
        self._sub = bus.subscribe(OBSERVED, self._on_tick)

    def hold_when(self, predicate: Callable[[], bool], timeout_s: float) -> int:
        """Stop acking at the first tick at which ``predicate()`` is true; returns that tick's stamp.

        The predicate runs on the session's receiving thread before the tick is acked, after every
        message that arrived before the tick (a step event the executor sent before acking the tick
        before it, say)."""
        with self._cond:
            self._when = predicate
            held = self._cond.wait_for(lambda: self._held is not None, timeout_s)
        assert held, f"no tick within {timeout_s} s at which {predicate} held"
        return self._held

    def release(self) -> None:
        """Ack the held tick and every one after it."""
        with self._cond:
            stamp, self._held = self._held, None
        assert stamp is not None, "the gate holds no tick"
        self._ack(stamp)

    def close(self) -> None:
        self._bus.undeclare(self._sub)
        self._bus.undeclare(self._acks)

    def _on_tick(self, observed: ObservedState) -> None:
        stamp = observed.header.stamp_ns
        with self._cond:
            if self._held is not None:
                return  # the held tick, re-sent while the twin waits
            if self._when is not None and self._when():
                self._held, self._when = stamp, None
                self._cond.notify_all()
                return
        self._ack(stamp)

    def _ack(self, stamp: int) -> None:
        self._acks.publish(TickAck(header=self._acks.header(stamp), service=self.name, stamp_ns=stamp))
