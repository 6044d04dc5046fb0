"""The typed bus between real processes on a private router."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest
import zenoh

from common import codec
from common.bus import QOS, Bus, BusConfig, encoding_for
from common.errors import BusError
from common.messages import (
    Header,
    Health,
    JointState,
    ObservedState,
    Plan,
    ReactionRequest,
    TickAck,
    WorldDescription,
)
from common.procs import Proc, wait_for
from common.topics import OBSERVED, PLAN, REACTION, WORLD, health_topic, tick_ack_topic


class Inbox:
    """Collects messages delivered on zenoh's threads."""

    def __init__(self) -> None:
        self.items: list = []
        self._lock = threading.Lock()

    def __call__(self, msg) -> None:
        with self._lock:
            self.items.append(msg)

    def __len__(self) -> int:
        with self._lock:
            return len(self.items)


def observed(seq: int) -> ObservedState:
    return ObservedState(
        header=Header(robot="sim", seq=seq, stamp_ns=seq * 2_000_000),
        joints=JointState(names=["j1", "j2"], positions=[0.1 * seq, 0.2], velocities=[0.0, 0.0]),
    )


@pytest.fixture
def ticker(router, tmp_path):
    proc = Proc.module("tests.peers.ticker", "--router", router, log=tmp_path / "ticker.log")
    with Bus(BusConfig(router=router), "sim", "probe") as probe:
        wait_for(lambda: ("sim", "ticker") in probe.alive() or not proc.alive())
    assert proc.alive(), proc.output()
    yield proc
    assert proc.stop() == 0, proc.output()


def test_two_processes_exchange_typed_messages(bus, ticker):
    acks = Inbox()
    bus.subscribe(tick_ack_topic("ticker"), acks)
    pub = bus.publisher(OBSERVED)
    for seq in range(5):
        pub.publish(observed(seq))
    wait_for(lambda: len(acks) == 5)
    assert all(isinstance(a, TickAck) for a in acks.items)
    assert [a.stamp_ns for a in acks.items] == [seq * 2_000_000 for seq in range(5)]


def test_malformed_payloads_are_counted_and_logged_and_good_ones_still_handled(bus, ticker):
    acks = Inbox()
    bus.subscribe(tick_ack_topic("ticker"), acks)
    key = OBSERVED.key("sim")
    good = codec.encode(observed(1))
    wrong_type = codec.encode(Health(header=Header("sim", 0, 0), service="x", state="ready"))
    bus.session.put(key, os.urandom(64), encoding=encoding_for(ObservedState))
    bus.session.put(key, wrong_type, encoding=encoding_for(Health))
    bus.session.put(key, good[:-5], encoding=encoding_for(ObservedState))
    bus.session.put(key, b"\xc1", encoding=zenoh.Encoding.ZENOH_BYTES)
    bus.publisher(OBSERVED).publish(observed(7))
    wait_for(lambda: len(acks) == 1)
    assert acks.items[0].stamp_ns == 7 * 2_000_000

    def decode_errors() -> int:
        replies = bus.query(health_topic("ticker").key("sim"))
        return replies[0][1].counters["decode_errors"] if replies else 0

    wait_for(lambda: decode_errors() == 4)
    assert ticker.alive()
    log = ticker.output()
    assert log.count("dropped a payload that does not decode") == 4
    assert key in log and "expected ObservedState, the sample says it is Health" in log


def test_publishing_the_wrong_type_on_a_topic_is_refused(bus):
    pub = bus.publisher(OBSERVED)
    with pytest.raises(BusError, match="carries ObservedState, not TickAck"):
        pub.publish(TickAck(header=Header("sim", 0, 0), service="x", stamp_ns=0))


def test_a_failing_callback_is_counted_and_the_subscription_keeps_working(bus):
    got = Inbox()

    def handler(msg: ObservedState) -> None:
        if msg.header.seq == 0:
            raise RuntimeError("boom")
        got(msg)

    bus.subscribe(OBSERVED, handler)
    pub = bus.publisher(OBSERVED)
    time.sleep(0.1)
    pub.publish(observed(0))
    pub.publish(observed(1))
    wait_for(lambda: len(got) == 1)
    assert bus.stats.totals()["callback_errors"] == 1


def test_an_undeclared_subscription_receives_nothing_more_and_the_others_go_on(router, bus):
    done, going_on = Inbox(), Inbox()
    first = bus.subscribe(OBSERVED, done)
    bus.subscribe(OBSERVED, going_on)
    with Bus(BusConfig(router=router), "sim", "peer") as peer:
        pub = peer.publisher(OBSERVED)
        wait_for(lambda: pub.publish(observed(0)) or len(done) > 0)
        bus.undeclare(first)
        pub.publish(observed(1))
        pub.publish(observed(2))
        wait_for(lambda: going_on.items and going_on.items[-1].header.seq == 2)
    assert {m.header.seq for m in done.items} == {0}


def test_messages_of_two_topics_arrive_in_the_order_they_were_sent(router, bus):
    """Lockstep relies on it: what a peer publishes before its tick-ack reaches everyone before the tick
    that ack releases, whichever topic it travels on."""
    got = Inbox()
    bus.subscribe(OBSERVED, lambda msg: got(("observed", msg.header.seq)))
    bus.subscribe(tick_ack_topic("peer"), lambda msg: got(("ack", msg.header.seq)))
    sent = []
    with Bus(BusConfig(router=router), "sim", "peer") as peer:
        observed_pub, ack_pub = peer.publisher(OBSERVED), peer.publisher(tick_ack_topic("peer"))
        time.sleep(0.2)
        for seq in range(400):
            header = Header(robot="sim", seq=seq, stamp_ns=seq)
            if seq % 3:
                ack_pub.publish(TickAck(header=header, service="peer", stamp_ns=seq))
                sent.append(("ack", seq))
            else:
                observed_pub.publish(observed(seq))
                sent.append(("observed", seq))
        wait_for(lambda: len(got) == len(sent))
    assert got.items == sent


def test_liveliness_is_seen_when_a_service_is_ready_and_lost_when_it_dies(router, tmp_path, bus):
    events = Inbox()
    bus.watch_alive(lambda robot, service, alive: events((robot, service, alive)))
    proc = Proc.module("services.twin", "--router", router, log=tmp_path / "twin.log")
    try:
        wait_for(lambda: ("sim", "twin", True) in events.items)
        proc.signal(signal.SIGKILL)
        wait_for(lambda: ("sim", "twin", False) in events.items, timeout=30)
    finally:
        proc.stop()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_service_stops_cleanly_on_signal(router, tmp_path, bus, sig):
    proc = Proc.module("services.planner", "--router", router, log=tmp_path / "planner.log")
    wait_for(lambda: ("sim", "planner") in bus.alive())
    proc.signal(sig)
    assert proc.popen.wait(30) == 0, proc.output()
    assert "planner stopped" in proc.output()
    proc.stop()


def test_a_signal_while_the_main_thread_holds_the_stop_events_lock_still_stops_it(router, tmp_path, bus):
    proc = Proc.module("tests.peers.locked", "--router", router, log=tmp_path / "locked.log")
    try:
        wait_for(lambda: "holding the stop's lock" in proc.output() or not proc.alive())
        proc.signal(signal.SIGTERM)
        assert proc.popen.wait(30) == 0, proc.output()
        assert "locked stopped" in proc.output()
    finally:
        proc.stop(timeout=1)


def test_a_service_hung_on_stop_writes_where_it_hangs_to_its_log(router, tmp_path, bus):
    args = ("--router", router, "--set", "stop_report_s=0.5")
    proc = Proc.module("tests.peers.stuck", *args, log=tmp_path / "stuck.log")
    try:
        wait_for(lambda: ("sim", "stuck") in bus.alive() or not proc.alive())
        assert proc.alive(), proc.output()
        proc.signal(signal.SIGTERM)
        wait_for(lambda: "hold_the_stop" in proc.output(), timeout=30)
        assert "Timeout (0:00:00.500000)!" in proc.output() and proc.alive()
    finally:
        proc.stop(timeout=1)


def test_health_is_ready_once_the_service_is_up(router, tmp_path, bus):
    # open loop: a reactive executor is degraded while no reactivity service is alive (its fail-safe)
    proc = Proc.module(
        "services.executor", "--router", router, "--set", "mode=open_loop", log=tmp_path / "executor.log"
    )
    try:
        key_expr = health_topic("executor").key("sim")
        wait_for(lambda: [h for _, h in bus.query(key_expr) if h.state != "starting"])
        ((key, health),) = bus.query(key_expr)
        assert key == "rt/sim/executor/health"
        assert health.state == "ready" and health.service == "executor" and health.pid == proc.popen.pid
        assert 0 < health.ready_s <= health.uptime_s, "time to ready, from the process's start"
    finally:
        assert proc.stop() == 0


def test_a_bad_config_field_is_named_and_the_service_refuses_to_start(router, tmp_path):
    proc = Proc.module(
        "services.twin", "--router", router, "--set", "bus.lease_ms=oops", log=tmp_path / "t.log"
    )
    assert proc.exit_code(10) == 2
    assert "$.bus.lease_ms" in proc.output()


def test_close_is_idempotent(router):
    b = Bus(BusConfig(router=router), "sim", "x")
    b.close()
    b.close()
    assert b.session.is_closed()


def test_an_unreachable_router_is_a_clear_error():
    said = r"^no zenoh router answers at tcp/127.0.0.1:1 \(waited 200 ms\), or it admits only sessions with a"
    with pytest.raises(BusError, match=said):
        Bus(BusConfig(router="tcp/127.0.0.1:1", connect_timeout_ms=200), "sim", "x")


def test_an_endpoint_that_is_not_one_says_how_to_write_one():
    with pytest.raises(BusError, match=r"^'127.0.0.1:7447' is not a zenoh endpoint: write <protocol>/"):
        Bus(BusConfig(router="127.0.0.1:7447", connect_timeout_ms=200), "sim", "x")


H = Header(robot="sim", seq=0, stamp_ns=0)


def test_each_topic_travels_with_its_traffic_classs_qos(bus):
    """State streams give way (drop) instead of delaying anyone; safety traffic is real-time and express;
    commands are never dropped."""
    topics = {OBSERVED: "state", REACTION: "safety", PLAN: "command", WORLD: "state"}
    seen: dict[str, zenoh.Sample] = {}
    for topic in topics:
        bus.subscribe_raw(topic.key("sim"), lambda sample: seen.setdefault(str(sample.key_expr), sample))
    messages = {
        OBSERVED: ObservedState(header=H),
        REACTION: ReactionRequest(H, "rx", "exec.halt", "p", 0),
        PLAN: Plan(H, "p", 0, [], []),
        WORLD: WorldDescription(H, scene="plug", seed=0, robot="openarm"),
    }
    for topic, msg in messages.items():
        bus.publisher(topic).publish(msg)
    wait_for(lambda: len(seen) == len(topics))
    for topic, traffic in topics.items():
        sample = seen[topic.key("sim")]
        assert (sample.congestion_control, sample.priority, sample.express) == QOS[traffic], topic.id
