"""The MCAP of a run replays: a fresh reactivity service fed the recorded traffic reacts as the live one did.

A reactive coaster episode (in_hand and object_localization trigger; geom.adapt places the bottle)
is recorded in-process, then every channel except the reactivity service's own (``reactivity/*``)
and health is replayed onto a private router into a reactivity process started for it with the
stack's RT settings. Its reaction requests and events must be the recorded ones in the same order:
the same request ids, policies, plans, step ids, attempts, superseded ids and triggers (RT, monitor,
rung), the same event kinds: its windows and timeouts run on message sim time, and request ids are
made from the plan id and a count per plan, so the recorded planner and executor answers name the
requests the fresh service makes.

How the replay is paced matters; neither the recorded pace (rate 1) nor full speed reproduces the
run. The service handles its inputs on one thread in the order they reach its queue, but zenoh calls
each subscription back on a thread of its own: observed states, slow to decode, fall behind while
a small answer on another topic overtakes them, by three samples at rate 1 on a loaded machine
(seen: a plan update taken in 30 ms early re-armed a monitor against the old expected state, and
it triggered again). Live, the twin's lockstep bounds that: no next sample before the tick-acks.
So the replay here is in lockstep too: it sends the recorded messages in file order, and an input
of the service only once what went out before it on the service's other topics was handled (a
sample: its tick-ack; any other input: the service's handled count). Full speed where the order
cannot matter (idle ticks), a round trip per input where it can.

What even that cannot reproduce is the order of the answers sent between ticks: the planner's (it
acks the tick after its answer, so an answer lands within a tick of its request) and the executor's
update results, sent when an update comes, not on a tick. Each reaches the live service and the
recorder on either side of a tick boundary as it happens, so the sim stamps of what
follows an answer (a "resolved", a re-armed monitor's next trigger) may differ by a control period
or two; the stamps are held to that and the decisions to equality.

Both streams are compared from the episode's reset on: the live service ran episodes before this
one, a fresh one did not, and each drops everything when the sim clock goes back. The reset is
where the service's own tick-acks go back in sim time; the acks travel with its reactions on one
stream, so they place the cut on both sides alike.
"""

from __future__ import annotations

import threading
from collections import Counter
from pathlib import Path

import msgspec
import pytest

from cli.run import recording, run_episode, stack_settings
from cli.scenario import RunResult
from common.bus import Bus, BusConfig, Publisher
from common.messages import Header, ReactionRequest, TickAck
from common.messages.reactivity import ReactionEvent
from common.procs import Proc, private_router, wait_for
from common.recording import Recording
from common.recording.replay import topic_filter
from common.topics import MONITOR_STATUS, OBSERVED, REACTION, Topic
from services.reactivity.service import INPUTS
from tests.e2e.episodes import EPISODE_WALL_S, ROBOT, scenario, shown

pytestmark = pytest.mark.timeout(240)
"""The first test also brings a stack up (within rtamp up's budget, 120 s) before its episode (90 s)."""

REACTIVITY_OWN = f"rt/{ROBOT}/{REACTION.service}/"
REPLAYED = topic_filter(exclude=(f"{REACTION.service}/*", "*/health"))
Output = ReactionRequest | ReactionEvent
BLANK = Header(ROBOT, 0, 0)
UNCLOCKED_SHIFT_NS = 20_000_000
"""Two control periods: how far an answer that is not clocked can land from where the live service saw it."""


def _episode_outputs(stream: list[msgspec.Struct]) -> list[list[Output]]:
    """The service's requests and events from the episode's reset on, grouped by the tick-ack that
    closes them (the last group: what came after the last ack)."""
    groups: list[list[Output]] = [[]]
    last_ack: int | None = None
    for msg in stream:
        if isinstance(msg, TickAck):
            if last_ack is not None and msg.stamp_ns < last_ack:  # the reset: keep its sample's outputs
                groups = [groups[-1]]
            last_ack = msg.stamp_ns
            groups.append([])
        elif isinstance(msg, (ReactionRequest, ReactionEvent)):
            groups[-1].append(msg)
    return groups


def _decision(msg: Output) -> tuple:
    """What the service decided, without when: a request's id, policy, plan, step, attempt and
    triggers; an event's kind, request, policy, monitors and attempt."""
    if isinstance(msg, ReactionRequest):
        triggers = [(t.rt, t.monitor_id, t.policy) for t in msg.triggers]
        where = (msg.plan_id, msg.revision, msg.action_id, msg.step_id)
        return ("request", msg.request_id, msg.policy, *where, msg.attempt, msg.supersedes, triggers)
    return ("event", msg.kind, msg.request_id, msg.policy, msg.monitors, msg.attempt)


def _flat(groups: list[list[Output]]) -> list[Output]:
    return [m for group in groups for m in group]


def _record(stacks, log: Path) -> RunResult:
    bus = stacks.on("reactive")
    with recording(bus, log):
        return run_episode(bus, scenario("coaster"), wall_timeout_s=EPISODE_WALL_S)


def _fresh_reactivity(router: str, log: Path) -> Proc:
    sets = stack_settings(scenario("coaster"), mode="reactive", seed=0, recording="")["reactivity"]
    args = [arg for s in sets for arg in ("--set", s)]
    return Proc.module("services.reactivity", "--router", router, *args, log=log)


def _handled(bus: Bus, type_name: str) -> int:
    """How many messages of the type the fresh service has handled (its status's count)."""
    replies = bus.query(MONITOR_STATUS.key(ROBOT), timeout=1.0)
    return max((status.handled.get(type_name, 0) for _key, status in replies), default=0)


class Outputs:
    """Everything the fresh service publishes, in its order (one subscription: one thread, no swaps)."""

    def __init__(self, bus: Bus) -> None:
        self.stream: list[msgspec.Struct] = []
        self.acks = 0
        self._seen = threading.Condition()
        bus.subscribe_any(REACTIVITY_OWN + "*", self._on)

    def _on(self, _key: str, msg: msgspec.Struct) -> None:
        with self._seen:
            self.stream.append(msg)
            self.acks += isinstance(msg, TickAck)
            self._seen.notify_all()

    def wait_acks(self, count: int) -> None:
        with self._seen:
            assert self._seen.wait_for(lambda: self.acks >= count, 10), f"no tick-ack for sample {count}"


def _body(msg: msgspec.Struct) -> msgspec.Struct:
    return msgspec.structs.replace(msg, header=BLANK)


class _Lockstep:
    """Waits until the fresh service has handled what was sent on a topic: a sample by its tick-ack,
    any other input by the handled count of its type in the service's status."""

    def __init__(self, bus: Bus, outputs: Outputs) -> None:
        self._bus, self._outputs = bus, outputs
        self.unconfirmed: dict[str, tuple[str, int]] = {}
        """Key -> (type, how many of it must be handled) for what was sent and not yet seen handled."""

    def confirm_all_but(self, key: str = "") -> None:
        for other, (type_name, count) in list(self.unconfirmed.items()):
            if other == key:
                continue
            if other == OBSERVED.key(ROBOT):
                self._outputs.wait_acks(count)
            else:
                wait_for(lambda t=type_name, n=count: _handled(self._bus, t) >= n, timeout=30, period=0.001)
            del self.unconfirmed[other]


def _replay_in_lockstep(bus: Bus, recorded: Recording, outputs: Outputs) -> Counter[str]:
    """Publish the replayed channels in file order, and every input of the service only once what
    was sent on its other topics has been handled (messages of one topic keep their order anyway).
    An input equal to the last one on its topic but for its header (the idle executor's expected
    state, tick after tick) needs no such wait: taken a sample early or late, it changes nothing; so
    the idle ticks go through unpaced. Returns what was sent, by type."""
    inputs = {t.key(ROBOT) for t in INPUTS}
    publishers: dict[str, Publisher] = {}
    last: dict[str, msgspec.Struct] = {}
    sent: Counter[str] = Counter()
    lockstep = _Lockstep(bus, outputs)
    for rec in recorded.messages(REPLAYED):
        msg = rec.message()
        body = _body(msg) if rec.key in inputs else None
        ordered = rec.key == OBSERVED.key(ROBOT) or (body is not None and last.get(rec.key) != body)
        if ordered:
            lockstep.confirm_all_but(rec.key)
        if rec.key not in publishers:
            service, name = rec.key.split("/")[2:]
            publishers[rec.key] = bus.publisher(Topic(service, name, type(msg)))
        publishers[rec.key].publish(msg)
        sent[rec.type_name] += 1
        if ordered:
            lockstep.unconfirmed[rec.key] = (rec.type_name, sent[rec.type_name])
            last[rec.key] = body
    lockstep.confirm_all_but()
    return sent


def test_a_run_replayed_into_a_fresh_reactivity_service_reproduces_its_reactions_in_order(
    stacks, tmp_path, reported
):
    log = tmp_path / "coaster.mcap"
    result = _record(stacks, log)
    reported.append(result)
    assert result.plan.end == "finished" and not result.errors, shown(result)
    assert {"in_hand", "object_localization"} <= result.reactions.triggered.keys()

    recorded = Recording(log)
    live = _episode_outputs([r.message() for r in recorded.messages(lambda k: k.startswith(REACTIVITY_OWN))])

    with (
        private_router(tmp_path) as router,
        Bus(BusConfig(router=router), ROBOT, "e2e-replay") as bus,
        _fresh_reactivity(router, tmp_path / "reactivity.log") as proc,
    ):
        outputs = Outputs(bus)
        wait_for(lambda: (ROBOT, REACTION.service) in bus.alive() or not proc.alive(), timeout=30)
        assert proc.alive(), proc.output()
        sent = _replay_in_lockstep(bus, recorded, outputs)
    assert sent["ObservedState"] and not {"ReactionRequest", "ReactionEvent"} & sent.keys()

    fresh = _episode_outputs(outputs.stream)
    assert len(fresh) >= len(live), "the fresh service handled every sample the live one had acked"
    expected, got = _flat(live), _flat(fresh[: len(live)])
    requests = [m for m in expected if isinstance(m, ReactionRequest)]
    assert {t.rt for r in requests for t in r.triggers} >= {"in_hand", "object_localization"}
    assert [m.request_id for m in got if isinstance(m, ReactionRequest)] == [r.request_id for r in requests]
    assert [_decision(m) for m in got] == [_decision(m) for m in expected]
    shifts = [abs(a.header.stamp_ns - b.header.stamp_ns) for a, b in zip(got, expected, strict=True)]
    assert max(shifts) <= UNCLOCKED_SHIFT_NS, f"sim stamps moved by {max(shifts) / 1e6:g} ms"
