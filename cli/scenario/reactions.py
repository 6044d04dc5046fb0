"""What the reactions of one episode were, and how long detection and reaction took; no bus.

Fed the episode's traffic with each message's arrival wall time
(:meth:`ReactionTracker.handle`) and told when each perturbation took effect
(:meth:`ReactionTracker.effect`). A trigger is attributed to the latest
effect before it: the first trigger in an effect's interval is timed from the
first observed sample its monitor saw violated (detection, the event's
``since_ns``) and from the effect (injection), and the reaction latency from
that trigger to the updated plan executing: the executor's update result
``applied`` (geom.* / symb.*), the step event that follows (step.complete), or
the first expected state holding the arms (exec.halt, teleop.error). Wall
times are arrival times; an observed sample's is kept for the detection's.
"""

from __future__ import annotations

from collections import Counter
from typing import NamedTuple

import msgspec

from cli.scenario.result import Latency, Reaction, Reactions
from common.messages import (
    ExpectedState,
    ObservedState,
    PlanEvent,
    PlanUpdateResult,
    PolicyResult,
    ReactionRequest,
    StepEvent,
)
from common.messages.reactivity import TRIGGER_EVENTS, ReactionEvent
from services.reactivity.instances import rt_of

__all__ = ["ReactionTracker"]

_UPDATING = {"geom.adapt", "geom.replan", "symb.replan"}
_HOLDING = {"exec.halt", "teleop.error"}
_ESCALATIONS = {"escalated", "exhausted", "timed_out"}


class _Seen(NamedTuple):
    sim_ns: int
    wall_ns: int
    msg: msgspec.Struct


class _Effect(NamedTuple):
    name: str
    sim_ns: int
    wall_ns: int


class ReactionTracker:
    """See the module docstring."""

    def __init__(self) -> None:
        self._seen: list[_Seen] = []
        self._effects: list[_Effect] = []
        self._observed_wall: dict[int, int] = {}
        """Sim stamp of each observed state -> its arrival wall time."""

    def effect(self, name: str, sim_ns: int, wall_ns: int) -> None:
        """Perturbation ``name`` took effect at ``sim_ns`` (seen at ``wall_ns``)."""
        self._effects.append(_Effect(name, sim_ns, wall_ns))

    def handle(self, msg: msgspec.Struct, wall_ns: int) -> None:
        if isinstance(msg, ObservedState):
            self._observed_wall.setdefault(msg.header.stamp_ns, wall_ns)
            return
        if isinstance(msg, ExpectedState) and not msg.holding:
            return
        if isinstance(
            msg,
            (
                ReactionEvent,
                ReactionRequest,
                PolicyResult,
                PlanUpdateResult,
                StepEvent,
                PlanEvent,
                ExpectedState,
            ),
        ):
            self._seen.append(_Seen(msg.header.stamp_ns, wall_ns, msg))

    def _of(self, kind: type) -> list[_Seen]:
        """The messages of ``kind`` in sim-time order (the topics of one tick arrive in any order)."""
        return sorted((s for s in self._seen if isinstance(s.msg, kind)), key=lambda s: s.sim_ns)

    def summary(self, origin_ns: int) -> Reactions:
        """Triggers, policies, escalations and every request (``sim_s`` from ``origin_ns``)."""
        events = [s.msg for s in self._of(ReactionEvent)]
        triggered = Counter(rt_of(m) for e in events if e.kind in TRIGGER_EVENTS for m in e.monitors)
        requests = [s for s in self._of(ReactionRequest)]
        return Reactions(
            triggered=dict(triggered),
            policies=dict(Counter(s.msg.policy for s in requests)),
            escalations=[
                f"{e.kind} {e.policy or ''}: {e.detail}".strip() for e in events if e.kind in _ESCALATIONS
            ],
            merged=sum(e.kind == "merged" for e in events),
            requests=[self._reaction(s, origin_ns) for s in requests],
        )

    def _reaction(self, seen: _Seen, origin_ns: int) -> Reaction:
        req: ReactionRequest = seen.msg
        return Reaction(
            request_id=req.request_id,
            policy=req.policy,
            rts=sorted({t.rt for t in req.triggers}),
            step_id=req.step_id,
            sim_s=(seen.sim_ns - origin_ns) / 1e9,
            attempt=req.attempt,
            result=self._result_of(req.request_id),
        )

    def _result_of(self, request_id: str) -> str:
        for s in self._seen:
            if isinstance(s.msg, PlanUpdateResult) and s.msg.request_id == request_id:
                return s.msg.status
            if (
                isinstance(s.msg, PolicyResult)
                and s.msg.request_id == request_id
                and s.msg.status != "applied"
            ):
                return s.msg.status
        return ""

    def latencies(self) -> list[Latency]:
        """One entry per effect, in the order they took effect."""
        effects = sorted(self._effects, key=lambda e: e.sim_ns)
        triggers = [s for s in self._of(ReactionEvent) if s.msg.kind == "triggered"]
        out = []
        for i, effect in enumerate(effects):
            until = effects[i + 1].sim_ns if i + 1 < len(effects) else None
            trigger = next(
                (t for t in triggers if t.sim_ns >= effect.sim_ns and (until is None or t.sim_ns < until)),
                None,
            )
            out.append(self._latency(effect, trigger))
        return out

    def _latency(self, effect: _Effect, trigger: _Seen | None) -> Latency:
        if trigger is None:
            return Latency(effect.name)
        event: ReactionEvent = trigger.msg
        rt = ", ".join(sorted({rt_of(m) for m in event.monitors}))
        request = next(
            (
                s
                for s in self._of(ReactionRequest)
                if s.sim_ns >= trigger.sim_ns and {t.monitor_id for t in s.msg.triggers} & set(event.monitors)
            ),
            None,
        )
        done = self._reacted(request) if request is not None else None
        since = event.since_ns
        since_wall = self._observed_wall.get(since) if since is not None else None
        return Latency(
            perturbation=effect.name,
            rt=rt,
            policy=request.msg.policy if request is not None else (event.policy or ""),
            detection_sim_s=(trigger.sim_ns - since) / 1e9 if since is not None else None,
            detection_wall_s=(trigger.wall_ns - since_wall) / 1e9 if since_wall is not None else None,
            reaction_sim_s=(done.sim_ns - trigger.sim_ns) / 1e9 if done else None,
            reaction_wall_s=(done.wall_ns - min(trigger.wall_ns, request.wall_ns)) / 1e9 if done else None,
            reacted_by=_describe(done.msg) if done else "",
            injection_sim_s=(trigger.sim_ns - effect.sim_ns) / 1e9,
            injection_wall_s=(trigger.wall_ns - effect.wall_ns) / 1e9,
        )

    def _reacted(self, request: _Seen) -> _Seen | None:
        """The first message (in sim time) showing the updated plan executing after ``request``."""
        policy = request.msg.policy
        for s in sorted(self._seen, key=lambda s: s.sim_ns):
            if s.sim_ns < request.sim_ns:
                continue
            msg = s.msg
            if policy in _UPDATING and isinstance(msg, PlanUpdateResult) and msg.status == "applied":
                return s
            if policy == "step.complete" and isinstance(msg, StepEvent):
                return s
            if policy in _HOLDING and isinstance(msg, ExpectedState):
                return s
        return None


def _describe(msg: msgspec.Struct) -> str:
    match msg:
        case PlanUpdateResult():
            return f"update {msg.revision} applied"
        case StepEvent():
            return f"step {msg.step_id} {msg.event}"
        case PlanEvent():
            return f"plan {msg.event}"
        case ExpectedState():
            return "arms held"
    return type(msg).__name__
