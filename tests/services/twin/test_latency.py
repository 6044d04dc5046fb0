"""Sensor latency on a private router: the observed state is an old observation, stamped when it was made."""

from __future__ import annotations

import threading

import pytest

from common.bus import Bus, BusConfig
from common.messages import Header, Injection, MoveObject, TickAck, Vec3
from common.procs import wait_for
from common.topics import INJECTION, INJECTION_RESULT, OBSERVED, tick_ack_topic
from tests.services.twin.test_service import Inbox, start_twin

PERIOD_NS = 10_000_000
SHIFT_M = 0.05


class Stepper:
    """The one clocked service of a lockstep twin: acks the newest observed stamp, tick by tick."""

    def __init__(self, bus: Bus) -> None:
        self.observed = Inbox()
        bus.subscribe(OBSERVED, self.observed)
        self._acks = bus.publisher(tick_ack_topic("stepper"))
        self.acked = -1

    def newest(self) -> int:
        return max((m.header.stamp_ns for m in self.observed.snapshot()), default=-1)

    def ack(self, stamp_ns: int) -> None:
        self._acks.publish(TickAck(header=self._acks.header(stamp_ns), service="stepper", stamp_ns=stamp_ns))
        self.acked = stamp_ns

    def run_until_observed(self, stamp_ns: int) -> None:
        """Ack every tick until a state stamped ``stamp_ns`` arrives (that one is left unacked)."""
        while True:
            wait_for(lambda: self.newest() > self.acked, timeout=30)
            newest = self.newest()
            if newest >= stamp_ns:
                return
            self.ack(newest)


@pytest.mark.parametrize("latency_ms", [0, 50])
def test_observed_state_lags_sim_time_by_the_latency_and_lockstep_still_advances(
    router, tmp_path, latency_ms
):
    latency_ns = latency_ms * 1_000_000
    settings = ("clock=lockstep", "clocked=[stepper]", f"latency_s={latency_ms / 1000}")
    proc = start_twin(router, tmp_path / "twin.log", *settings)
    with Bus(BusConfig(router=router), "sim", "stepper") as bus:
        stepper, results = Stepper(bus), Inbox()
        bus.subscribe(INJECTION_RESULT, results)
        try:
            wait_for(lambda: len(stepper.observed) >= 1, timeout=30)
            seen = 10 * PERIOD_NS
            stepper.run_until_observed(seen)
            # The twin now waits for the ack of `seen`; an injection sent meanwhile lands after that ack.
            shift = MoveObject(object="coaster", delta=Vec3(0.0, SHIFT_M, 0.0))
            header = Header(robot="sim", seq=0, stamp_ns=0)
            bus.publisher(INJECTION).publish(Injection(header=header, request_id="i1", fault=shift))
            threading.Event().wait(0.3)
            stepper.ack(seen)
            wait_for(lambda: len(results) == 1, timeout=30)
            applied_ns = results.snapshot()[0].header.stamp_ns
            stepper.run_until_observed(applied_ns + 3 * PERIOD_NS)
        finally:
            assert proc.stop() == 0, proc.output()
    assert applied_ns - seen == latency_ns, "sim time is the latency ahead of the newest observation"
    states = stepper.observed.snapshot()
    stamps = sorted({m.header.stamp_ns for m in states})
    assert stamps == list(range(0, stamps[-1] + 1, PERIOD_NS)), "lockstep advanced tick by tick"
    y0 = states[0].objects["coaster"].position.y
    for (
        state
    ) in states:  # the observation stamped `applied_ns` was made just before the move, at that instant
        moved = state.objects["coaster"].position.y - y0
        expected = SHIFT_M if state.header.stamp_ns > applied_ns else 0.0
        assert moved == pytest.approx(expected, abs=1e-3), f"coaster as observed at {state.header.stamp_ns}"
