"""The tests' lockstep gate against a stand-in twin on a private router: what it acks, where it holds."""

from __future__ import annotations

import threading
import time

import pytest

from common.bus import Bus, BusConfig
from common.messages import Header, JointState, ObservedState, TickAck
from common.procs import wait_for
from common.topics import OBSERVED, tick_ack_topic
from tests.tick_gate import TickGate


def _tick(stamp_ns: int) -> ObservedState:
    return ObservedState(
        header=Header(robot="sim", seq=0, stamp_ns=stamp_ns),
        joints=JointState(names=["j1"], positions=[0.0], velocities=[0.0]),
    )


class Twin:
    """Publishes ticks as a lockstep twin does and records the gate's acks."""

    def __init__(self, bus: Bus, gate: TickGate) -> None:
        self._acks: list[int] = []
        self._lock = threading.Lock()
        bus.subscribe(tick_ack_topic(gate.name), self._on_ack)
        self._pub = bus.publisher(OBSERVED)

    def _on_ack(self, ack: TickAck) -> None:
        with self._lock:
            self._acks.append(ack.stamp_ns)

    def acks(self) -> list[int]:
        with self._lock:
            return list(self._acks)

    def tick(self, stamp_ns: int) -> None:
        self._pub.publish(_tick(stamp_ns))


def test_the_gate_acks_every_tick_and_holds_at_the_first_new_one_its_predicate_holds_for(router, bus):
    gate = TickGate(bus)
    with Bus(BusConfig(router=router), "sim", "twin") as peer:
        twin = Twin(peer, gate)
        wait_for(lambda: twin.tick(0) or 0 in twin.acks())
        ready = threading.Event()
        gate.hold_when(ready.is_set)
        twin.tick(1)
        wait_for(lambda: 1 in twin.acks())
        ready.set()
        twin.tick(1)  # re-sent (the twin waited on another service): acked again, not held
        wait_for(lambda: twin.acks().count(1) == 2)
        twin.tick(2)
        assert gate.wait_held(5.0) == 2
        twin.tick(2)  # re-sent while held
        time.sleep(0.3)
        assert 2 not in twin.acks()
        gate.release()
        wait_for(lambda: 2 in twin.acks())
        twin.tick(3)
        wait_for(lambda: 3 in twin.acks())
    gate.close()
    gate.close()


def test_a_wait_that_times_out_disarms_the_gate_and_close_releases_a_hold(router, bus):
    gate = TickGate(bus)
    gate.hold_when(lambda: False)
    with pytest.raises(AssertionError, match="no tick within"):
        gate.wait_held(0.05)
    with Bus(BusConfig(router=router), "sim", "twin") as peer:
        twin = Twin(peer, gate)
        wait_for(lambda: twin.tick(6) or 6 in twin.acks())
        gate.hold_when(lambda: True)  # armable again: the failed wait disarmed it
        twin.tick(7)
        assert gate.wait_held(5.0) == 7
        gate.close()
        wait_for(lambda: 7 in twin.acks())
