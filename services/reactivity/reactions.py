"""The reaction in flight: requesting, merging, superseding, escalating and resolving it.

At most one request is pending. While it is:

* its monitors stay disarmed, so a persisting deviation does not flood requests;
* a new selection of *higher* severity supersedes it: a new request carries
  the old triggers and the new ones, and answers to the old id are ignored;
  one of equal or lower severity is merged into it (its monitors are covered
  by the reaction in flight and re-armed with it);
* "not applicable" from the planner (or "refused" from the executor) moves
  every monitor of the request one rung up its own ladder, and the highest of
  those rungs is requested next; past the end of a ladder comes
  ``teleop.error``; a planner that does not answer within ``reply_timeout_s``
  (sim time) counts as "not applicable".

How a request resolves depends on who acts on it: planner policies when the
executor reports the plan update *applied* (only then do its monitors re-arm,
against the new expected state); ``step.complete`` when its step ends;
``exec.halt`` when the monitors that asked for it are clear again (the halt's
cause is gone); ``teleop.error`` when the plan or the step moved on.

Request ids are ``rx<n>-<plan id>``, ``n`` counting the requests about that
plan: unique (plan ids are), and made from the inputs alone, so a fresh
service fed a recording mints the ids the planner's and executor's recorded
answers name (a count over the service's life or its wall time would not).
Requests outside any plan are ``rx<n>-idle-<sim ns>``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import msgspec

from common.messages import (
    PLANNER_POLICIES,
    SEVERITY,
    ExpectedState,
    Header,
    PlanUpdateResult,
    PolicyResult,
    ReactionRequest,
    StepEvent,
)
from common.messages.reactivity import ReactionEvent
from services.reactivity.selection import HALT, LAST_RESORT, Rung, highest

__all__ = ["Pending", "Reactions", "Resolution"]

STEP_ENDS = frozenset({"finished", "preempted", "failed"})


@dataclass
class Pending:
    """The request in flight, the rung of every monitor it covers, and where the plan stood."""

    request: ReactionRequest
    rungs: dict[str, Rung]
    since_ns: int
    context: tuple[str, int, str]

    @property
    def policy(self) -> str:
        return self.request.policy


@dataclass
class Resolution:
    """What the engine must do after a reaction changed: messages to send, monitors to re-arm."""

    messages: list[ReactionRequest | ReactionEvent] = field(default_factory=list)
    rearm: list[str] = field(default_factory=list)


def _context(exp: ExpectedState) -> tuple[str, int, str]:
    return (exp.plan_id, exp.revision, exp.step_id)


class Reactions:
    """Owns the pending request; every method returns a :class:`Resolution`."""

    def __init__(self, robot: str, reply_timeout_s: float) -> None:
        self.robot = robot
        self.reply_timeout_ns = round(reply_timeout_s * 1e9)
        self.pending: Pending | None = None
        self._counts: Counter[str] = Counter()

    def _header(self, now_ns: int) -> Header:
        return Header(robot=self.robot, seq=0, stamp_ns=now_ns)

    def _event(
        self, now_ns: int, kind: str, request: ReactionRequest, monitors: list[str], detail: str
    ) -> ReactionEvent:
        return ReactionEvent(
            header=self._header(now_ns),
            kind=kind,
            request_id=request.request_id,
            policy=request.policy,
            monitors=monitors,
            detail=detail,
            attempt=request.attempt,
        )

    def _send(
        self,
        rungs: dict[str, Rung],
        exp: ExpectedState,
        now_ns: int,
        attempt: int,
        supersedes: str,
        reason: str,
    ) -> ReactionRequest:
        """A new request for these rungs, about where the plan stands now (or the step a timed-out
        explicit monitor ran with); it becomes the pending one."""
        action_id, step_id = next((r.step for r in rungs.values() if r.step), (exp.action_id, exp.step_id))
        request = ReactionRequest(
            header=self._header(now_ns),
            request_id=self._request_id(exp.plan_id, now_ns),
            policy=highest(rungs.values()),
            plan_id=exp.plan_id,
            revision=exp.revision,
            action_id=action_id,
            step_id=step_id,
            triggers=[msgspec.structs.replace(r.trigger, policy=r.policy) for r in rungs.values()],
            attempt=attempt,
            supersedes=supersedes,
            reason=reason,
        )
        self.pending = Pending(request, rungs, now_ns, _context(exp))
        return request

    def _request_id(self, plan_id: str, now_ns: int) -> str:
        self._counts[plan_id] += 1
        n = self._counts[plan_id]
        return f"rx{n}-{plan_id}" if plan_id else f"rx{n}-idle-{now_ns}"

    def select(self, batch: list[Rung], exp: ExpectedState, now_ns: int) -> Resolution:
        """A closed selection window: request it, supersede the pending one, or merge into it."""
        rungs = {r.monitor_id: r for r in batch}
        policy = highest(batch)
        out = Resolution()
        pending = self.pending
        if pending is not None and SEVERITY[policy] <= SEVERITY[pending.policy]:
            pending.rungs.update(rungs)
            detail = f"{policy} trigger(s) covered by the pending {pending.policy}"
            out.messages.append(self._event(now_ns, "merged", pending.request, list(rungs), detail))
            return out
        supersedes, reason = "", f"{len(rungs)} monitor(s) triggered"
        if pending is not None:
            rungs = {**pending.rungs, **rungs}
            supersedes, reason = (
                pending.request.request_id,
                f"{policy} supersedes the pending {pending.policy}",
            )
        request = self._send(rungs, exp, now_ns, 0, supersedes, reason)
        if pending is not None:
            out.messages.append(
                self._event(now_ns, "superseded", pending.request, list(pending.rungs), reason)
            )
        out.messages += [request, self._event(now_ns, "requested", request, list(rungs), reason)]
        return out

    def escalate(self, why: str, exp: ExpectedState, now_ns: int) -> Resolution:
        """The pending policy cannot be applied: one rung up every ladder, or give up."""
        pending = self.pending
        out = Resolution()
        if pending is None:
            return out
        failed = pending.policy
        climbed = {mid: nxt for mid, r in pending.rungs.items() if (nxt := r.next(failed)) is not None}
        if not climbed:
            self.pending = None
            detail = f"{failed} {why}; no rung left above it"
            out.messages.append(
                self._event(now_ns, "exhausted", pending.request, list(pending.rungs), detail)
            )
            return out
        reason = f"{failed} {why}"
        attempt = pending.request.attempt + 1
        request = self._send(climbed, exp, now_ns, attempt, pending.request.request_id, reason)
        last = " (last resort)" if request.policy == LAST_RESORT and failed != LAST_RESORT else ""
        detail = f"{reason}; escalating to {request.policy}{last}"
        out.messages += [
            self._event(now_ns, "escalated", pending.request, list(climbed), detail),
            request,
            self._event(now_ns, "requested", request, list(climbed), detail),
        ]
        return out

    def resolve(self, now_ns: int, detail: str) -> Resolution:
        pending, self.pending = self.pending, None
        if pending is None:
            return Resolution()
        event = self._event(now_ns, "resolved", pending.request, list(pending.rungs), detail)
        return Resolution([event], list(pending.rungs))

    def _is_pending(self, request_id: str) -> bool:
        return self.pending is not None and self.pending.request.request_id == request_id

    def on_policy_result(self, result: PolicyResult, exp: ExpectedState, now_ns: int) -> Resolution:
        if result.status == "not_applicable" and self._is_pending(result.request_id):
            return self.escalate(
                f"not applicable: {result.reason}" if result.reason else "not applicable", exp, now_ns
            )
        return Resolution()

    def on_update_result(self, result: PlanUpdateResult, exp: ExpectedState, now_ns: int) -> Resolution:
        if not self._is_pending(result.request_id):
            return Resolution()
        if result.status == "applied":
            return self.resolve(now_ns, f"plan update applied (revision {result.revision})")
        return self.escalate(f"update refused: {result.reason}", exp, now_ns)

    def on_step_event(self, event: StepEvent, now_ns: int) -> Resolution:
        pending = self.pending
        if (
            pending
            and pending.policy == "step.complete"
            and event.event in STEP_ENDS
            and event.step_id == pending.request.step_id
        ):
            return self.resolve(now_ns, f"step {event.step_id} {event.event}")
        return Resolution()

    def on_sample(self, exp: ExpectedState, now_ns: int, is_clear: Callable[[str], bool]) -> Resolution:
        """Resolutions and timeouts that depend on time and state rather than on an answer."""
        pending = self.pending
        if pending is None:
            return Resolution()
        if pending.policy == HALT:
            causes = [mid for mid, r in pending.rungs.items() if r.policy == HALT]
            if all(is_clear(mid) for mid in causes):
                return self.resolve(now_ns, "the cause of the halt cleared")
        elif pending.policy == LAST_RESORT:
            if _context(exp) != pending.context:
                return self.resolve(now_ns, "the plan moved on after the operator's answer")
        elif pending.policy in PLANNER_POLICIES and now_ns - pending.since_ns >= self.reply_timeout_ns:
            return self.escalate(f"got no answer within {self.reply_timeout_ns / 1e9:g} s", exp, now_ns)
        return Resolution()

    def forget(self, monitor_ids: set[str], now_ns: int) -> Resolution:
        """Monitors went away; a step.complete or halt with none left is resolved."""
        pending = self.pending
        if pending is None or not monitor_ids & pending.rungs.keys():
            return Resolution()
        remaining = pending.rungs.keys() - monitor_ids
        if not remaining and pending.policy in ("step.complete", HALT):
            return self.resolve(now_ns, "its monitors stopped")
        return Resolution()
