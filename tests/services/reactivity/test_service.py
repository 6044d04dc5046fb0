"""The reactivity process on a private router, fed real messages in lockstep.

Each sample is published and then its tick-ack awaited, so a test knows the
service has handled it (and everything published before it) before looking
at what came out.
"""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import msgspec
import pytest

from common.bus import Bus
from common.messages import Fact, Health, MonitorStatus, ObservedState, Pose, ReactionRequest, TickAck, Vec3
from common.messages.reactivity import ReactionEvent
from common.procs import Proc, wait_for
from common.topics import (
    EXPECTED,
    MONITOR_COMMAND,
    MONITOR_STATUS,
    OBSERVED,
    POLICY_RESULT,
    REACTION,
    STEP_EVENT,
    UPDATE_RESULT,
    health_topic,
)
from tests.services.reactivity.builders import (
    PERIOD_NS,
    SYMBOLIC_RT,
    applied,
    expected,
    monitor_command,
    not_applicable,
    observed,
    step_event,
    write_rt,
)

IN_HAND = "in_hand(hand=right, object=container)"
PULL = {"a": "right", "p": "plug", "s": "socket", "hand": "right"}
DISCONNECT = "disconnect(a=right, hand=right, p=plug, s=socket)@pull"
TARGET = "object_localization(object=target)"
INPUT_TOPICS = {
    "ExpectedState": EXPECTED,
    "MonitorCommand": MONITOR_COMMAND,
    "StepEvent": STEP_EVENT,
    "PolicyResult": POLICY_RESULT,
    "PlanUpdateResult": UPDATE_RESULT,
}


class Driver:
    """Feeds the service and collects what it publishes."""

    def __init__(self, bus: Bus) -> None:
        self._bus = bus
        self._sent: Counter[str] = Counter()
        self._lock = threading.Condition()
        self.requests: list[ReactionRequest] = []
        self.events: list[ReactionEvent] = []
        self.statuses: list[MonitorStatus] = []
        self.acked = -1
        self.acks: Counter[int] = Counter()
        self._taken = 0
        self._observed = bus.publisher(OBSERVED)
        self._pubs = {name: bus.publisher(topic) for name, topic in INPUT_TOPICS.items()}
        self._into = {
            ReactionRequest: self.requests,
            ReactionEvent: self.events,
            MonitorStatus: self.statuses,
        }
        # One subscription for everything the service publishes: zenoh calls each
        # subscription back on its own thread, and a request must not arrive after
        # the tick-ack that follows it.
        bus.subscribe_any(REACTION.key("sim").rsplit("/", 1)[0] + "/*", self._on_output)

    def _on_output(self, _key: str, msg: msgspec.Struct) -> None:
        with self._lock:
            if isinstance(msg, TickAck):
                self.acked = max(self.acked, msg.stamp_ns)
                self.acks[msg.stamp_ns] += 1
            elif type(msg) in self._into:
                self._into[type(msg)].append(msg)
            self._lock.notify_all()

    def send(self, msg: msgspec.Struct) -> None:
        """Publish ``msg`` and wait until the service has handled it.

        Zenoh calls each subscription back on its own thread, so without this a
        sample sent next could overtake it.
        """
        name = type(msg).__name__
        self._pubs[name].publish(msg)
        self._sent[name] += 1
        wait_for(lambda: self._handled(name) >= self._sent[name], timeout=30, period=0.005)

    def _handled(self, name: str) -> int:
        replies = self._bus.query(MONITOR_STATUS.key("sim"), timeout=1.0)
        return max((status.handled.get(name, 0) for _key, status in replies), default=0)

    def sample(self, obs: ObservedState) -> None:
        """Publish one observed state and wait until the service has acknowledged it."""
        self._observed.publish(obs)
        with self._lock:
            assert self._lock.wait_for(lambda: self.acked >= obs.header.stamp_ns, 5), (
                f"no tick-ack for {obs.header}"
            )

    def run(self, samples: list[ObservedState]) -> list[ReactionRequest]:
        """Feed the samples; return the requests that came since the last call."""
        for obs in samples:
            self.sample(obs)
        with self._lock:
            new, self._taken = self.requests[self._taken :], len(self.requests)
        return new

    def status_at(self, stamp_ns: int) -> MonitorStatus:
        with self._lock:
            assert self._lock.wait_for(lambda: any(s.header.stamp_ns >= stamp_ns for s in self.statuses), 5)
            return next(s for s in self.statuses if s.header.stamp_ns >= stamp_ns)


def _start(router: str, log: Path, *overrides: str) -> Proc:
    args = ["--router", router]
    for item in overrides:
        args += ["--set", item]
    return Proc.module("services.reactivity", *args, log=log)


@contextmanager
def reactivity(router: str, bus: Bus, tmp_path: Path, *overrides: str) -> Iterator[Driver]:
    """A ready reactivity process (token seen, a first tick-ack received) and its driver."""
    with _start(router, tmp_path / "reactivity.log", *overrides) as proc:
        wait_for(lambda: ("sim", "reactivity") in bus.alive() or not proc.alive(), timeout=30)
        assert proc.alive(), proc.output()
        driver = Driver(bus)
        first = observed(0)
        wait_for(lambda: driver._observed.publish(first) or driver.acked >= 0, timeout=30, period=0.1)
        yield driver


def t(i: int) -> int:
    return (i + 1) * PERIOD_NS


def run_deviating(driver: Driver, start: int, count: int, **deviation: float) -> list[ReactionRequest]:
    return driver.run([observed(t(i), **deviation) for i in range(start, start + count)])


@pytest.fixture
def driver(router, bus, tmp_path) -> Iterator[Driver]:
    with reactivity(router, bus, tmp_path) as d:
        yield d


def test_in_hand_is_active_exactly_while_bound_holds(driver):
    driver.send(expected("pick", bound=False))
    run_deviating(driver, 0, 2)
    assert IN_HAND not in {m.monitor_id for m in driver.status_at(t(1)).monitors}
    driver.send(expected("pick", bound=True))
    run_deviating(driver, 2, 2)
    assert IN_HAND in {m.monitor_id for m in driver.status_at(t(3)).monitors}
    driver.send(expected("pick", bound=False))
    run_deviating(driver, 4, 2)
    assert IN_HAND not in {m.monitor_id for m in driver.status_at(t(5)).monitors}


def test_in_hand_tolerance_follows_the_action_and_noise_within_the_debounce_does_not_trigger(driver):
    driver.send(expected("pick"))
    assert run_deviating(driver, 0, 20, container_dx=0.02) == []
    driver.send(expected("pour", {"r": "narrow_bottle"}))
    noisy = [observed(t(20 + i), container_dx=0.02 if i % 4 < 2 else 0.0) for i in range(40)]
    assert driver.run(noisy) == []
    (req,) = run_deviating(driver, 60, 10, container_dx=0.009)
    assert req.policy == "geom.adapt" and req.triggers[0].parameters["position_m"] == 0.006


def test_two_deviating_objects_merge_into_one_request_and_not_applicable_walks_the_ladder_to_teleop(driver):
    driver.send(expected("pour"))
    (req,) = run_deviating(driver, 0, 12, container_dx=0.03, target_dx=0.05)
    assert {t.monitor_id for t in req.triggers} == {IN_HAND, TARGET}
    seen = [req.policy]
    for i in range(3):
        driver.send(not_applicable(req))
        (req,) = run_deviating(driver, 12 + i, 1, container_dx=0.03, target_dx=0.05)
        assert {t.monitor_id for t in req.triggers} == {IN_HAND, TARGET}
        seen.append(req.policy)
    assert seen == ["geom.adapt", "geom.replan", "symb.replan", "teleop.error"]
    kinds = [e.kind for e in driver.events]
    assert kinds.count("escalated") == 3 and kinds.count("triggered") == 2


def test_a_new_rt_from_a_directory_works_and_geom_plus_symb_replan_give_symb_replan(router, bus, tmp_path):
    rts = tmp_path / "rts"
    write_rt(rts, "upright", SYMBOLIC_RT)
    with reactivity(router, bus, tmp_path, f"library=['{rts}']") as driver:
        driver.send(expected("pour"))
        tilt = [Fact("tilted", ("container",))]
        tilted = [
            msgspec.structs.replace(observed(t(i), container_dx=0.05), facts=tilt if i >= 5 else [])
            for i in range(12)
        ]
        (req,) = driver.run(tilted)
    assert req.policy == "symb.replan"
    assert {t.rt for t in req.triggers} == {"in_hand", "upright"}, [
        (e.kind, e.header.stamp_ns, e.monitors) for e in driver.events
    ]


def _pull(i: int, lag: float) -> ObservedState:
    return msgspec.structs.replace(
        observed(t(i)), end_effectors={"right": Pose(position=Vec3(0.3 - lag, 0, 0.1))}
    )


def test_disconnect_completes_its_step_on_the_drop_and_stops_with_it(driver):
    driver.send(expected("unplug", {}, step="pull", commanded_ee={"right": Pose(position=Vec3(0.3, 0, 0.1))}))
    driver.send(monitor_command("start", "disconnect", "pull", PULL))
    assert driver.run([_pull(i, 0.012) for i in range(10)]) == []
    assert DISCONNECT in {m.monitor_id for m in driver.status_at(t(9)).monitors}
    (req,) = driver.run([_pull(i, 0.001) for i in range(10, 22)])
    assert req.policy == "step.complete" and req.step_id == "pull"
    driver.send(step_event("pull", "preempted"))
    driver.run([_pull(22, 0.001)])
    assert DISCONNECT not in {m.monitor_id for m in driver.status_at(t(22)).monitors}
    assert driver.events[-1].kind == "resolved"


def test_disconnect_runs_its_timeout_ladder_when_no_drop_comes_within_timeout_s(driver):
    driver.send(expected("unplug", {}, step="pull", commanded_ee={"right": Pose(position=Vec3(0.3, 0, 0.1))}))
    driver.send(monitor_command("start", "disconnect", "pull", PULL, t_ns=t(0)))
    slow = [
        msgspec.structs.replace(_pull(0, 0.012), header=observed(i * 10 * PERIOD_NS).header)
        for i in range(1, 18)
    ]
    (req,) = driver.run(slow)
    assert req.policy == "symb.replan" and req.header.stamp_ns >= t(0) + 1_500_000_000
    assert any(e.kind == "timed_out" for e in driver.events)


def test_estop_wins_and_goes_out_on_the_first_sample_that_shows_it(router, bus, tmp_path):
    with reactivity(router, bus, tmp_path, "selection_window_s=5.0") as driver:
        driver.send(expected("pour"))
        assert run_deviating(driver, 0, 10, container_dx=0.05) == []  # in_hand waits in a 5 s window
        (req,) = run_deviating(driver, 10, 1, container_dx=0.05, estop=True)
    assert req.policy == "exec.halt" and req.header.stamp_ns == t(10)
    assert {t.monitor_id for t in req.triggers} == {"estop()", IN_HAND}


def test_a_more_severe_trigger_supersedes_the_pending_request(driver):
    driver.send(expected("pour"))
    (first,) = run_deviating(driver, 0, 12, container_dx=0.05)
    assert run_deviating(driver, 12, 30, container_dx=0.05) == []
    (halt,) = run_deviating(driver, 42, 1, container_dx=0.05, estop=True)
    assert halt.policy == "exec.halt" and halt.supersedes == first.request_id
    assert {t.monitor_id for t in halt.triggers} == {"estop()", IN_HAND}
    driver.send(applied(first))
    assert (
        run_deviating(driver, 43, 5, container_dx=0.05, estop=True) == []
    )  # superseded: its answer is ignored
    superseded = [e.request_id for e in driver.events if e.kind == "superseded"]
    assert superseded == [first.request_id]


def test_monitors_re_arm_only_when_the_executor_reports_the_update_applied(driver):
    driver.send(expected("pour"))
    (req,) = run_deviating(driver, 0, 12, container_dx=0.05)
    assert run_deviating(driver, 12, 30, container_dx=0.05) == []
    driver.send(msgspec.structs.replace(not_applicable(req), status="applied", reason=""))
    driver.send(expected("pour", revision=1))
    assert run_deviating(driver, 42, 20, container_dx=0.05) == []  # the planner's word is not enough
    driver.send(applied(req))
    (again,) = run_deviating(driver, 62, 12, container_dx=0.05)
    assert again.policy == "geom.adapt" and again.revision == 1


def test_a_tick_a_waiting_lockstep_twin_sends_again_is_acked_again_but_handled_once(driver):
    """The twin re-sends the tick it waits on (a clocked planner may take seconds): monitors must not
    see one sample twice."""
    tick = observed(t(0))
    driver.sample(tick)
    handled = driver._handled("ObservedState")
    driver._observed.publish(tick)
    with driver._lock:
        assert driver._lock.wait_for(lambda: driver.acks[tick.header.stamp_ns] == 2, 5)
    assert driver._handled("ObservedState") == handled


def test_a_broken_rt_stops_the_service_at_start_with_the_precise_error(router, tmp_path):
    rts = tmp_path / "rts"
    write_rt(rts, "broken", SYMBOLIC_RT.replace("symb.replan, teleop.error", "symb.replan, geom.adapt"))
    with _start(router, tmp_path / "r.log", f"library=['{rts}']") as proc:
        assert proc.exit_code(15) == 1
    assert f"{rts / 'broken.yaml'}:8: reaction.trigger[1]: a ladder escalates" in proc.output()


def test_with_skip_a_broken_rt_is_reported_and_the_others_run(router, bus, tmp_path):
    rts = tmp_path / "rts"
    write_rt(rts, "broken", "activation: sometimes\n")
    with reactivity(router, bus, tmp_path, f"library=['{rts}']", "on_invalid_rt=skip") as driver:
        driver.send(expected("pick"))
        run_deviating(driver, 0, 1)
        status = driver.status_at(t(0))
        (_, health), *_ = bus.query(health_topic("reactivity").key("sim"))
    assert "in_hand" in status.library and "broken.yaml:1" in status.errors[0]
    assert isinstance(health, Health) and health.state == "degraded" and "broken.yaml" in health.reason
