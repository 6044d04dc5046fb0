"""What ``rtamp up`` knows of each process while it waits: up once past starting with its token seen."""

from __future__ import annotations

from cli.startup import Startup
from common.messages import Header, Health

HEADER = Header(robot="sim", seq=0, stamp_ns=0)


def health(service: str, state: str, *, uptime_s: float = 1.0, ready_s: float = 0.0) -> Health:
    return Health(header=HEADER, service=service, state=state, uptime_s=uptime_s, ready_s=ready_s)


def test_a_process_is_up_once_its_health_is_past_starting_and_its_token_is_seen():
    startup = Startup(["router", "twin", "detector"], began=100.0)
    startup.heard("rt/sim/router/health", health("router", "ready", ready_s=0.4))
    startup.heard("rt/sim/twin/health", health("twin", "starting", uptime_s=2.5))
    assert startup.update(alive=set(), now=101.0) == [], "no token seen yet"
    assert startup.update(alive={"router", "twin"}, now=101.5) == ["router"], "the twin is still starting"
    startup.heard("rt/sim/detector/health", health("detector", "degraded", ready_s=1.2))
    startup.heard("rt/sim/twin/health", health("twin", "ready", ready_s=2.9))
    assert startup.update(alive={"router", "twin", "detector"}, now=103.0) == ["twin", "detector"]
    assert startup.waiting() == []
    assert startup.up_at == {"router": 1.5, "twin": 3.0, "detector": 3.0}


def test_each_process_is_described_by_where_it_is_and_by_its_own_time_once_up():
    startup = Startup(["router", "twin", "planner", "swapped"], began=0.0)
    startup.heard("k", health("twin", "starting", uptime_s=2.5))
    startup.heard("k", health("router", "ready", ready_s=0.4))
    startup.heard("k", health("swapped", "degraded"))
    assert startup.describe("planner") == "not on the bus yet"
    assert startup.describe("twin") == "starting for 2.5 s"
    assert startup.describe("router") == "ready, its liveliness token not seen yet"
    shown = startup.still_starting(now=3.0).plain.strip().split("; ")
    assert shown[0] == "3.0 s, 0/4 up"
    assert shown[1].split(", ") == [
        "router ready",
        "its liveliness token not seen yet",
        "twin starting for 2.5 s",
        "planner not on the bus yet",
        "swapped degraded",
        "its liveliness token not seen yet",
    ]
    startup.update(alive={"router", "swapped"}, now=3.5)
    assert startup.came_up_line("router") == "  router      ready in 0.40 s"
    no_ready_s = "  swapped     up after 3.50 s (degraded)"  # a process not on our runtime
    assert startup.came_up_line("swapped") == no_ready_s


def test_health_of_a_process_outside_the_graph_is_ignored():
    startup = Startup(["router"], began=0.0)
    startup.heard("k", health("stranger", "ready"))
    startup.heard("k", "not a health message")
    assert startup.health == {}
