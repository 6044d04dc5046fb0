"""Replay: a recording goes back onto the bus, on its keys, in order, with its spacing."""

from __future__ import annotations

import threading
import time

import pytest

from common.messages import Header, Health, ObservedState, StepEvent
from common.procs import wait_for
from common.recording import McapLog, Recording, replay, topic_filter
from common.topics import OBSERVED, STEP_EVENT, health_topic

T0 = 1_700_000_000_000_000_000
SPACING_NS = 50_000_000
N = 6


def header(seq: int) -> Header:
    return Header(robot="sim", seq=seq, stamp_ns=seq * 1000)


@pytest.fixture
def recording(tmp_path) -> Recording:
    """N observed states 50 ms apart, a step event, and a health message."""
    path = tmp_path / "r.mcap"
    with McapLog(path) as log:
        for i in range(N):
            log.write(OBSERVED.key("sim"), ObservedState(header=header(i)), T0 + i * SPACING_NS)
        event = StepEvent(
            header=header(0), plan_id="p", revision=0, action_id="a", step_id="s", event="started"
        )
        log.write(STEP_EVENT.key("sim"), event, T0 + N * SPACING_NS)
        log.write("rt/sim/twin/health", Health(header=header(0), service="twin", state="ready"), T0)
    return Recording(path)


def collect(bus, topic, robot="sim") -> list:
    got: list = []
    bus.subscribe(topic, got.append, robot=robot)
    time.sleep(0.3)  # let the subscription reach the router before anything is published
    return got


def test_replays_on_original_keys_in_order_with_original_spacing(bus, recording):
    states = collect(bus, OBSERVED)
    events = collect(bus, STEP_EVENT)
    start = time.monotonic()
    sent = replay(bus, recording, rate=1.0, select=topic_filter())
    took = time.monotonic() - start
    wait_for(lambda: len(states) == N and len(events) == 1, timeout=30)
    assert [m.header.seq for m in states] == list(range(N))
    assert sent == {OBSERVED.key("sim"): N, STEP_EVENT.key("sim"): 1}
    assert took >= N * SPACING_NS / 1e9 * 0.95


def test_rate_zero_replays_as_fast_as_possible(bus, recording):
    states = collect(bus, OBSERVED)
    start = time.monotonic()
    replay(bus, recording, rate=0)
    assert time.monotonic() - start < N * SPACING_NS / 1e9 / 2
    wait_for(lambda: len(states) == N, timeout=30)


def test_health_is_left_out_by_default(bus, recording):
    healths = collect(bus, health_topic("twin"))
    sent = replay(bus, recording, rate=0, select=topic_filter())
    assert "rt/sim/twin/health" not in sent
    time.sleep(0.3)
    assert healths == []


def test_include_patterns_pick_topics_by_id():
    select = topic_filter(["executor/*"])
    assert select("rt/sim/executor/step_event")
    assert not select("rt/sim/twin/observed")
    assert topic_filter([], [])("rt/sim/twin/health")


def test_robot_option_republishes_under_another_robot(bus, recording):
    states = collect(bus, OBSERVED, robot="other")
    sent = replay(bus, recording, rate=0, select=topic_filter(["twin/observed"]), robot="other")
    wait_for(lambda: len(states) == N, timeout=30)
    assert sent == {OBSERVED.key("sim"): N}


def test_stop_ends_a_replay_early(bus, recording):
    stop = threading.Event()
    threading.Timer(0.1, stop.set).start()
    sent = replay(bus, recording, rate=0.1, stop=stop)
    assert sum(sent.values()) < N
