"""A test's own seat in a lockstep twin's clock, so the test acts at a tick it chose.

A lockstep twin runs as fast as its clocked services ack (the plug scene's unplug takes 0.6 s of wall
time on an idle machine), so a test that waits to see a step start and then injects a fault or kills
a process races the plan: under load the plan can end first. Name the gate among the twin's
``clocked`` services and it acks every tick, which also keeps the twin from outrunning the test's
session. :meth:`TickGate.hold_when` arms it: it stops at the first tick its predicate holds for, and
the twin waits there while the test acts (:meth:`TickGate.wait_held`), until :meth:`TickGate.release`.
What the test publishes before the release reaches the twin before the ack (one session, one link,
wire order), and the twin applies what it received before it steps. While held the twin applies
nothing (commands, injections, episode requests wait for the release): do not wait on their results
then.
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
        self._last = -1
        self._sub = bus.subscribe(OBSERVED, self._on_tick)

    def hold_when(self, predicate: Callable[[], bool]) -> None:
        """Arm the gate: it stops acking at the first new tick at which ``predicate()`` is true.

        Arm it before what makes the predicate true is set going (a plan published, say). The
        predicate runs on the session's receiving thread, before that tick is acked and after every
        message that arrived before it (a step event the executor sent before acking the tick before)."""
        with self._cond:
            assert self._when is None and self._held is None, "the gate is armed or holds a tick already"
            self._when = predicate

    def wait_held(self, timeout_s: float) -> int:
        """The stamp of the tick the gate holds, once it does; disarmed and failed after ``timeout_s``."""
        with self._cond:
            held = self._cond.wait_for(lambda: self._held is not None, timeout_s)
            predicate, self._when = self._when, None
        assert held, f"no tick within {timeout_s} s at which {predicate} held"
        return self._held

    def release(self) -> None:
        """Ack the held tick and every one after it (nothing to do when none is held)."""
        with self._cond:
            stamp, self._held = self._held, None
        if stamp is not None:
            self._ack(stamp)

    def close(self) -> None:
        """Release any hold and stop acking (safe to call twice): a twin still running would wait for
        this seat from then on, so close the gate after its twin has stopped."""
        with self._cond:
            self._when = None
        self.release()
        if self._sub is not None:
            self._bus.undeclare(self._sub)
            self._bus.undeclare(self._acks)
            self._sub = None

    def _on_tick(self, observed: ObservedState) -> None:
        stamp = observed.header.stamp_ns
        with self._cond:
            if self._held is not None:
                return  # the held tick, re-sent while the twin waits for it
            if stamp != self._last and self._when is not None and self._when():
                self._held, self._when = stamp, None
                self._cond.notify_all()
                return
            self._last = stamp
        self._ack(stamp)  # a new tick, or one the twin re-sent that the gate acked already

    def _ack(self, stamp: int) -> None:
        self._acks.publish(TickAck(header=self._acks.header(stamp), service=self.name, stamp_ns=stamp))
