"""The reactivity domain: messages in, messages out, no bus.

:class:`Engine` takes every input of the service (observed and expected
state, step events, monitor commands, planner and executor answers, detector
verdicts) through :meth:`Engine.handle` and returns what to publish: reaction
requests and reaction events. :meth:`Engine.status` builds the monitor status.
Time is the sim time of the messages; the last observed stamp is "now".

Per observed sample: activation (instances added or removed, parameters
re-resolved when the action changes), explicit timeouts, every bank's batched
measurement, the pending reaction's own deadlines, then selection.

A sample older than the last one means the twin was reset to a new episode:
every instance, the selection window, the pending reaction and the verdicts of
the last episode are dropped, so an engine that ran episodes before answers a
new one exactly as a fresh engine would (what makes a recorded run replayable
into a fresh service).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import msgspec

from common.messages import (
    DetectorVerdict,
    ExpectedState,
    Header,
    MonitorCommand,
    MonitorInfo,
    MonitorStatus,
    ObservedState,
    PlanUpdateResult,
    PolicyResult,
    StepEvent,
    Trigger,
)
from common.messages.reactivity import PendingReaction, ReactionEvent
from services.reactivity.activation import Activation
from services.reactivity.bank import Bank
from services.reactivity.facts import ViewCache
from services.reactivity.instances import Instance, monitor_id
from services.reactivity.library import Library
from services.reactivity.monitors import MonitorFunction
from services.reactivity.parameters import Resolved
from services.reactivity.reactions import STEP_ENDS, Reactions, Resolution
from services.reactivity.selection import Rung, Selector
from services.reactivity.snapshot import Snapshot, TableCache

__all__ = ["Engine", "EngineConfig"]

Out = list[msgspec.Struct]


class EngineConfig(NamedTuple):
    """``selection_window_s``: how long triggers count as "together" (sim time);
    ``reply_timeout_s``: how long a planner policy waits for an answer (sim time);
    ``status_period_s``: how often the status is due without a change (sim time);
    ``settle_speed_m_s``: an object observed faster than this between two samples is still on its way
    (the twin's 1 mm of noise a sample reads as 0.2 to 0.6 m/s at 100 Hz), and a selection naming it
    waits until it is not, for at most ``settle_s`` (see :mod:`services.reactivity.selection`)."""

    robot: str = "sim"
    selection_window_s: float = 0.01
    reply_timeout_s: float = 10.0
    status_period_s: float = 0.25
    settle_speed_m_s: float = 1.0
    settle_s: float = 0.5


def _finite(x: float) -> float:
    return x if math.isfinite(x) else 0.0


class Engine:
    """Monitors, selection and escalation over one robot's messages."""

    def __init__(self, library: Library, config: EngineConfig | None = None) -> None:
        self.library = library
        self.config = config or EngineConfig()
        self.expected = ExpectedState(header=self._header_at(0))
        self.now_ns = 0
        self._status_ns: int | None = None
        self._new_episode()
        self._handlers: dict[type, Callable[[Any], Out]] = {
            ObservedState: self.on_observed,
            ExpectedState: self.on_expected,
            StepEvent: self.on_step_event,
            MonitorCommand: self.on_monitor_command,
            PlanUpdateResult: self.on_update_result,
            PolicyResult: self.on_policy_result,
            DetectorVerdict: self.on_verdict,
        }

    def handle(self, msg: msgspec.Struct) -> Out:
        """Feed one input message; returns the reaction requests and events to publish."""
        return self._handlers[type(msg)](msg)

    def _header(self) -> Header:
        return self._header_at(self.now_ns)

    def _header_at(self, stamp_ns: int) -> Header:
        return Header(robot=self.config.robot, seq=0, stamp_ns=stamp_ns)

    def _new_episode(self) -> None:
        """The state one episode builds up, empty: at the start and when the sim clock goes back."""
        config = self.config
        self.activation = Activation(self.library.rts)
        self.banks: dict[type[MonitorFunction], Bank] = {}
        self.selector = Selector(config.selection_window_s, config.settle_s)
        self._positions: tuple[int, dict[str, tuple[float, float, float]]] = (0, {})
        self._moving: frozenset[str] = frozenset()
        self.reactions = Reactions(config.robot, config.reply_timeout_s)
        self.verdicts: dict[str, DetectorVerdict] = {}
        self._views = ViewCache()
        self._tables = TableCache()
        self._infos: dict[str, tuple[Resolved, MonitorInfo]] = {}
        self._untriggered: dict[tuple[str, str], int] = {}
        """(plan id, explicit monitor less its step) -> its runs in a row that ended without triggering."""
        self._changed = True

    # -- inputs -------------------------------------------------------------

    def on_observed(self, obs: ObservedState) -> Out:
        now = obs.header.stamp_ns
        if now < self.now_ns:
            self._new_episode()
            if self.expected.header.stamp_ns > now:  # the last episode's plan, not this one's
                self.expected = ExpectedState(header=self._header_at(now))
        self.now_ns = now
        self._moving = self._moved(obs)
        snap = Snapshot(
            obs, self.expected, self._views.views(obs, self.expected), self.verdicts, self._tables
        )
        change = self.activation.update(snap)
        expired = self.activation.expired(now)
        out: Out = []
        self._instances_changed(change.added, change.removed + expired, change.reparametrised, out)
        rungs = self._timeouts(expired, "timed out", out)
        for bank in self.banks.values():
            for row in bank.evaluate(snap):
                rung = self._fired(bank, row, snap, out)
                if rung is not None:
                    rungs.append(rung)
        self._apply(self.reactions.on_sample(self.expected, now, self._is_clear), out)
        self._select(rungs, out)
        return out

    def on_expected(self, exp: ExpectedState) -> Out:
        self.expected = exp
        return []

    def on_step_event(self, event: StepEvent) -> Out:
        out: Out = []
        if event.event in STEP_ENDS:
            gone = self.activation.stop_step(event.plan_id, event.step_id)
            self._instances_changed([], gone, False, out)
            rungs = self._timeouts(gone, f"its step {event.step_id} {event.event}", out)
            self._apply(self.reactions.on_step_event(event, self.now_ns), out)
            self._select(rungs, out)
        return out

    def on_monitor_command(self, cmd: MonitorCommand) -> Out:
        out: Out = []
        if cmd.command == "start":
            inst = self.activation.start(cmd, max(self.now_ns, cmd.header.stamp_ns))
            if inst is not None:
                self._instances_changed([inst], [], False, out)
            return out
        gone = self.activation.stop_step(cmd.plan_id, cmd.step_id, cmd.rt)
        self._instances_changed([], gone, False, out)
        self._select(self._timeouts(gone, f"stopped by step {cmd.step_id}", out), out)
        return out

    def on_update_result(self, result: PlanUpdateResult) -> Out:
        out: Out = []
        self._apply(self.reactions.on_update_result(result, self.expected, self.now_ns), out)
        return out

    def on_policy_result(self, result: PolicyResult) -> Out:
        out: Out = []
        self._apply(self.reactions.on_policy_result(result, self.expected, self.now_ns), out)
        return out

    def on_verdict(self, verdict: DetectorVerdict) -> Out:
        self.verdicts[verdict.action_id] = verdict
        return []

    # -- internals ----------------------------------------------------------

    def _bank_of(self, function: type[MonitorFunction]) -> Bank:
        if function not in self.banks:
            self.banks[function] = Bank(function)
        return self.banks[function]

    def _instances_changed(
        self, added: list[Instance], removed: list[Instance], reparam: bool, out: Out
    ) -> None:
        if not (added or removed or reparam):
            return
        self._changed = True
        touched = {i.rt.function for i in (*added, *removed)}
        for function in touched:
            self._bank_of(function).sync(
                [i for i in self.activation.instances.values() if i.rt.function is function]
            )
        if reparam:
            for bank in self.banks.values():
                bank.refresh_params()
        if removed:
            ids = {i.id for i in removed}
            for mid in ids:
                self._infos.pop(mid, None)
            self.selector.drop(ids)
            self._apply(self.reactions.forget(ids, self.now_ns), out)

    def _fired(self, bank: Bank, row: int, snap: Snapshot, out: Out) -> Rung | None:
        inst = bank.instances[row]
        inst.fired = True
        self._changed = True
        ctx = bank.context(snap, row)
        value, threshold = bank.reading(row)
        since = int(bank.since_ns[row])
        trigger = Trigger(
            rt=inst.rt.name,
            monitor_id=inst.id,
            bindings=inst.binding,
            detail=ctx.detail,
            value=_finite(value),
            offsets=ctx.offsets,
            threshold=_finite(threshold),
            stamp_ns=snap.now_ns,
            observed=ctx.observed,
            expected=ctx.expected,
            parameters={k: _finite(v) for k, v in inst.params.values.items()},
            since_ns=since,
        )
        ladder = tuple(inst.rt.template.reaction.trigger)
        policy = ladder[0] if ladder else None
        out.append(
            ReactionEvent(
                self._header(),
                "triggered",
                policy=policy,
                monitors=[inst.id],
                detail=ctx.detail,
                since_ns=since,
            )
        )
        return Rung(inst.id, ladder, 0, trigger) if ladder else None

    def _timeouts(self, gone: list[Instance], why: str, out: Out) -> list[Rung]:
        """Timeout rungs for explicit monitors that ended without having triggered.

        A run that follows runs of the same RT and binding in the plan that ended so too (the pull
        retried by a replan) starts a rung up for each: what they got was applied, and failed again.
        """
        rungs = []
        for inst in gone:
            ladder = tuple(inst.rt.template.reaction.timeout)
            if inst.step is None or not ladder:
                continue
            key = (inst.step.plan_id, monitor_id(inst.rt.name, inst.binding))
            if inst.fired:
                self._untriggered.pop(key, None)
                continue
            retries = self._untriggered.get(key, 0)
            self._untriggered[key] = retries + 1
            seconds = (self.now_ns - inst.started_ns) / 1e9
            detail = f"{inst.id} {why} after {seconds:.3f} s without triggering"
            if retries:
                detail += f", as the {retries} run(s) of it before did"
            trigger = Trigger(
                rt=inst.rt.name,
                monitor_id=inst.id,
                bindings=inst.binding,
                detail=detail,
                stamp_ns=self.now_ns,
            )
            rung = Rung(
                inst.id, ladder, min(retries, len(ladder)), trigger, (inst.step.action_id, inst.step.step_id)
            )
            out.append(
                ReactionEvent(
                    self._header(), "timed_out", policy=rung.policy, monitors=[inst.id], detail=detail
                )
            )
            rungs.append(rung)
        return rungs

    def _moved(self, obs: ObservedState) -> frozenset[str]:
        """The objects observed faster than ``settle_speed_m_s`` since the last sample."""
        now = obs.header.stamp_ns
        positions = {n: (p.position.x, p.position.y, p.position.z) for n, p in obs.objects.items()}
        last_ns, last = self._positions
        self._positions = (now, positions)
        if now <= last_ns:
            return frozenset()
        reach = self.config.settle_speed_m_s * (now - last_ns) / 1e9
        return frozenset(n for n, p in positions.items() if n in last and math.dist(p, last[n]) > reach)

    def _select(self, rungs: list[Rung], out: Out) -> None:
        batch = self.selector.offer(rungs, self.now_ns, self._moving)
        if batch:
            self._apply(self.reactions.select(batch, self.expected, self.now_ns), out)

    def _apply(self, res: Resolution, out: Out) -> None:
        out += res.messages
        if res.messages:
            self._changed = True
        for mid in res.rearm:
            inst = self.activation.instances.get(mid)
            if inst is not None:
                self.banks[inst.rt.function].rearm(mid)

    def _is_clear(self, monitor_id: str) -> bool:
        inst = self.activation.instances.get(monitor_id)
        return inst is None or self.banks[inst.rt.function].is_clear(monitor_id)

    # -- status -------------------------------------------------------------

    def status_due(self) -> bool:
        """A status is due on any change, and every ``status_period_s`` of sim time."""
        last = self._status_ns
        period = round(self.config.status_period_s * 1e9)
        return self._changed or last is None or self.now_ns - last >= period or self.now_ns < last

    def status(self) -> MonitorStatus:
        """Every instance with its reading, parameters and their sources; the pending request."""
        self._status_ns, self._changed = self.now_ns, False
        pending = self.reactions.pending
        rungs = pending.rungs if pending else {}
        request_id = pending.request.request_id if pending else ""
        infos = []
        for bank in self.banks.values():
            values, thresholds = bank.readings()
            for row, inst in enumerate(bank.instances):
                value, rung = values[row], rungs.get(inst.id)
                infos.append(
                    msgspec.structs.replace(
                        self._static_info(inst),
                        state="active" if bank.armed[row] else "triggered",
                        value=_finite(value),
                        threshold=_finite(thresholds[row]),
                        ladder_index=rung.index if rung else 0,
                        detail="" if math.isfinite(value) else "no data for its state yet",
                        request_id=request_id if rung else "",
                    )
                )
        summary = None
        if pending is not None:
            request = pending.request
            summary = PendingReaction(
                request.request_id, request.policy, list(pending.rungs), request.attempt, pending.since_ns
            )
        return MonitorStatus(
            header=self._header(),
            monitors=infos,
            pending=summary,
            library=sorted(self.library.rts),
            errors=[str(e) for e in self.library.errors],
        )

    def _static_info(self, inst: Instance) -> MonitorInfo:
        """The parts of an instance's status that change only with its parameters, built once."""
        cached = self._infos.get(inst.id)
        if cached is not None and cached[0] is inst.params:
            return cached[1]
        info = MonitorInfo(
            monitor_id=inst.id,
            rt=inst.rt.name,
            bindings=inst.binding,
            function=inst.rt.function.name,
            parameters={k: _finite(v) for k, v in inst.params.values.items()},
            parameter_sources=inst.params.sources,
            since_ns=inst.started_ns,
        )
        self._infos[inst.id] = (inst.params, info)
        return info
