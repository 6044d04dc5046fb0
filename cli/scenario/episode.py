"""One episode of a scenario on a running stack, as a state machine fed the bus traffic; no bus.

The runner (``cli/run.py``) feeds every message it receives with its arrival
wall time to :meth:`Episode.handle` and publishes what comes back, in order;
:meth:`Episode.start` gives the first message. The phases:

1. reset: an ``EpisodeRequest`` reset to the scenario's scene and seed; done
   when the twin's Outcome answering it comes (a refusal ends the episode);
2. the ``before_plan`` perturbations, each answered by an InjectionResult,
   then the next world description and 50 ms of observed states after it
   (the planner plans from the latest it has: this episode's, not the last
   one's end);
3. the plan request (``operator/plan_request``) and the executor accepting
   the planner's answer;
4. running: perturbations fire on schedule (:mod:`cli.scenario.schedule`),
   operator requests are answered as the scenario says, until the plan ends
   (``PlanEvent`` finished, aborted, failed; a ``PlanFailure``) or
   ``timeout_s`` of sim time passes;
5. after ``settle_s`` of sim time, an ``EpisodeRequest`` for the outcome; the
   Outcome answering it ends the episode and is judged by the criteria.

The executor's mode (from its expected states) and the reactivity service's
RTs (from its monitor status) are checked against the scenario: a stack set up
otherwise ends the episode with an error saying so.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from typing import Literal

import msgspec

from cli.scenario.criteria import evaluate, plan_end_ok
from cli.scenario.load import Loaded
from cli.scenario.reactions import ReactionTracker
from cli.scenario.result import Fired, Judgement, PlanEnd, RunResult
from cli.scenario.schedule import Due, Scheduler
from common.messages import (
    CommandResult,
    EpisodeRequest,
    ExpectedState,
    Header,
    Injection,
    InjectionResult,
    MonitorStatus,
    ObservedState,
    OperatorAnswer,
    OperatorRequest,
    Outcome,
    Plan,
    PlanEvent,
    PlanFailure,
    PlanRequest,
    SetReleaseForce,
    WorldDescription,
)

__all__ = ["Episode", "Phase"]

Phase = Literal["reset", "before_plan", "planning", "running", "settling", "measuring", "done"]
_ENDS = {"finished", "aborted", "failed", "refused"}
FRESH_NS = 50_000_000
"""Sim time of observed states after the episode's world before the plan is asked for, so the
planner (which keeps the latest of each) plans from this episode, not the last one's end."""


class Episode:
    """See the module docstring. ``mode`` and ``seed`` override the scenario's."""

    def __init__(self, loaded: Loaded, *, mode: str, seed: int, robot: str = "sim") -> None:
        self.loaded, self.scenario = loaded, loaded.scenario
        self.mode, self.seed, self.robot = mode, seed, robot
        self.phase: Phase = "reset"
        self.scheduler = Scheduler(self.scenario.perturbations)
        self.tracker = ReactionTracker()
        self.errors: list[str] = []
        self.outcome: Outcome | None = None
        self.plan_end = PlanEnd()
        self._tag = uuid.uuid4().hex[:8]
        self._now_ns = 0
        self._origin_ns: int | None = None
        self._ended_ns = 0
        self._reset_id, self._plan_request, self._outcome_id = self._id("reset"), self._id("plan"), ""
        self._plans: set[str] = set()
        self._current: tuple[str, int] = ("", 0)
        self._fired: dict[str, Due] = {}
        """Injection request id -> the perturbation it carries."""
        self._results: dict[int, Fired] = {}
        self._world_ns: int | None = None
        """Stamp of the first world description of this episode after its injections."""
        self._last_injection_ns = 0
        self._releases: dict[str, str] = {}
        """Plug -> perturbation name, for release forces whose effect is the plug leaving its socket."""
        self._checked_mode = self._checked_library = False
        self._started_wall_ns = 0
        self._last_wall_ns = 0

    # -- driving it -------------------------------------------------------------------------------

    @property
    def done(self) -> bool:
        return self.phase == "done"

    def start(self, wall_ns: int) -> list[msgspec.Struct]:
        """The first message: the episode's reset."""
        self._started_wall_ns = self._last_wall_ns = wall_ns
        s = self.scenario
        return [EpisodeRequest(self._header(), self._reset_id, "reset", scene=s.scene, seed=self.seed)]

    def handle(self, msg: msgspec.Struct, wall_ns: int) -> list[msgspec.Struct]:
        """Take one message (received at ``wall_ns``); what to publish now."""
        self._last_wall_ns = wall_ns
        if self.done:
            return []
        if isinstance(msg, ObservedState):
            self._now_ns = msg.header.stamp_ns
        self._check_stack(msg)
        if self.done:
            return []
        if self.phase in ("running", "settling"):
            self.tracker.handle(msg, wall_ns)
        handler: Callable[[msgspec.Struct, int], list[msgspec.Struct]] = getattr(self, f"_{self.phase}")
        return handler(msg, wall_ns)

    def give_up(self, why: str) -> None:
        """End the episode now (the runner's wall-clock guard): ``why`` becomes an error."""
        if not self.done:
            self.errors.append(why)
            if self._origin_ns is not None and not self.plan_end.end:
                self._end_plan("timeout", why)
            self.phase = "done"

    # -- phases -----------------------------------------------------------------------------------

    def _reset(self, msg: msgspec.Struct, wall_ns: int) -> list[msgspec.Struct]:
        if isinstance(msg, CommandResult) and msg.command_id == self._reset_id:
            return self._fail(f"the twin refused the reset: {msg.reason}")
        if isinstance(msg, Outcome) and msg.request_id == self._reset_id:
            self.phase, self._now_ns = "before_plan", 0  # the new episode's clock starts at 0
            return self._fire(self.scheduler.before_plan())
        return []

    def _before_plan(self, msg: msgspec.Struct, wall_ns: int) -> list[msgspec.Struct]:
        """Wait until the world the planner will plan from is this episode's: every injection
        answered, then a world description from after them, then observed states from after that."""
        match msg:
            case InjectionResult():
                self._on_injection_result(msg, wall_ns)
                if self.errors:
                    self.phase = "done"
            case WorldDescription() if (
                not self._unanswered() and msg.header.stamp_ns >= self._last_injection_ns
            ):
                self._world_ns = msg.header.stamp_ns if self._world_ns is None else self._world_ns
            case ObservedState() if self._world_ns is not None:
                if msg.header.stamp_ns >= self._world_ns + FRESH_NS:
                    return self._request_plan()
        return []

    def _request_plan(self) -> list[msgspec.Struct]:
        self.phase = "planning"
        goal = self.loaded.goal
        return [PlanRequest(self._header(), self._plan_request, goal, scene=self.scenario.scene)]

    def _planning(self, msg: msgspec.Struct, wall_ns: int) -> list[msgspec.Struct]:
        if isinstance(msg, PlanFailure) and msg.request_id == self._plan_request:
            self._end_plan("no plan", f"{msg.layer} layer: {msg.reason}")
            return self._fail(f"the planner found no plan: {msg.reason}")
        if isinstance(msg, Plan) and msg.request_id == self._plan_request:
            self._plans.add(msg.plan_id)
            self.scheduler.handle(msg)
        ours = isinstance(msg, PlanEvent) and (
            msg.request_id == self._plan_request or msg.plan_id in self._plans
        )
        if ours:  # the executor's event may come before the planner's plan: they travel on two topics
            if msg.event == "refused":
                self._end_plan("refused", msg.reason)
                return self._fail(f"the executor refused the plan: {msg.reason}")
            if msg.event == "accepted":
                self._origin_ns = msg.header.stamp_ns
                self._current = (msg.plan_id, msg.revision)
                self.phase = "running"
                self.tracker.handle(msg, wall_ns)
                return self._fire(self.scheduler.handle(msg))
        return []

    def _running(self, msg: msgspec.Struct, wall_ns: int) -> list[msgspec.Struct]:
        out = self._fire(self.scheduler.handle(msg))
        match msg:
            case InjectionResult():
                self._on_injection_result(msg, wall_ns)
            case ObservedState():
                self._watch_releases(msg, wall_ns)
                if self._now_ns - self._origin_ns > round(self.scenario.timeout_s * 1e9):
                    self._end_plan("timeout", f"no end within {self.scenario.timeout_s:g} s of sim time")
            case PlanEvent(event="accepted"):
                self._current = (msg.plan_id, msg.revision)
            case PlanEvent() if msg.plan_id == self._current[0] and msg.event in _ENDS:
                self._end_plan(msg.event, msg.reason, msg.revision, msg.header.stamp_ns)
            case PlanFailure():
                self._end_plan("no plan", f"{msg.layer} layer: {msg.reason}", at_ns=msg.header.stamp_ns)
            case OperatorRequest() if self.scenario.operator != "none":
                decision = self.scenario.operator
                out.append(OperatorAnswer(self._header(), msg.request_id, decision, operator="rtamp run"))
        return out

    def _settling(self, msg: msgspec.Struct, wall_ns: int) -> list[msgspec.Struct]:
        """Topics arrive in their own order (observed states may lag the plan's end): what happened
        before the end still counts."""
        if isinstance(msg, InjectionResult):
            self._on_injection_result(msg, wall_ns)
        if isinstance(msg, ObservedState):
            self._watch_releases(msg, wall_ns)
        if isinstance(msg, ObservedState) and self._now_ns >= self._ended_ns + round(
            self.scenario.settle_s * 1e9
        ):
            self.phase = "measuring"
            self._outcome_id = self._id("outcome")
            return [EpisodeRequest(self._header(), self._outcome_id, "outcome")]
        return []

    def _measuring(self, msg: msgspec.Struct, wall_ns: int) -> list[msgspec.Struct]:
        if isinstance(msg, Outcome) and msg.request_id == self._outcome_id:
            self.outcome = msg
            self.phase = "done"
        return []

    # -- perturbations ----------------------------------------------------------------------------

    def _fire(self, due: list[Due]) -> list[msgspec.Struct]:
        out = []
        for d in due:
            request_id = self._id(f"p{d.index}")
            self._fired[request_id] = d
            self._results[d.index] = Fired(
                self._name(d.index), type(d.perturbation.what).__name__, d.why, status="sent"
            )
            out.append(Injection(self._header(), request_id, d.perturbation.what))
        return out

    def _unanswered(self) -> bool:
        return any(f.status == "sent" for f in self._results.values())

    def _on_injection_result(self, result: InjectionResult, wall_ns: int) -> None:
        due = self._fired.get(result.request_id)
        if due is None:
            return
        name = self._name(due.index)
        at_s = (result.header.stamp_ns - self._origin_ns) / 1e9 if self._origin_ns is not None else None
        previous = self._results[due.index]
        self._results[due.index] = msgspec.structs.replace(
            previous, sim_s=at_s, status=result.status, reason=result.reason
        )
        self._last_injection_ns = max(self._last_injection_ns, result.header.stamp_ns)
        if result.status != "applied":
            self.errors.append(f"perturbation {name} was refused by the twin: {result.reason}")
            return
        what = due.perturbation.what
        if isinstance(what, SetReleaseForce):
            self._releases[what.plug] = name
        else:
            self.tracker.effect(name, result.header.stamp_ns, wall_ns)

    def _watch_releases(self, obs: ObservedState, wall_ns: int) -> None:
        """A release force takes effect when its plug leaves the socket (no ``connected`` fact)."""
        if not self._releases:
            return
        connected = {f.args[0] for f in obs.facts if f.predicate == "connected" and f.args}
        for plug in [p for p in self._releases if p not in connected]:
            self.tracker.effect(self._releases.pop(plug), obs.header.stamp_ns, wall_ns)

    def _name(self, index: int) -> str:
        return self.scenario.perturbations[index].label(index)

    # -- the stack as the scenario wants it --------------------------------------------------------

    def _check_stack(self, msg: msgspec.Struct) -> None:
        if isinstance(msg, ExpectedState) and not self._checked_mode:
            self._checked_mode = True
            if msg.mode != self.mode:
                self.give_up(
                    f"the executor runs in {msg.mode} mode, the run asks for {self.mode}: restart the "
                    f"executor with --set mode={self.mode}, or let rtamp run bring its own stack up"
                )
        if isinstance(msg, MonitorStatus) and not self._checked_library:
            self._checked_library = True
            running, wanted = sorted(msg.library), self.loaded.rts
            if running != wanted:
                self.give_up(
                    f"the reactivity service runs the RTs {', '.join(running) or 'none'}, the scenario's "
                    f"library has {', '.join(wanted) or 'none'}: restart it with that library, or let "
                    "rtamp run bring its own stack up"
                )

    # -- the end ----------------------------------------------------------------------------------

    def _end_plan(self, end: str, reason: str, revision: int | None = None, at_ns: int = 0) -> None:
        """The plan ended (at ``at_ns``, the event's stamp, or now): settle, then measure."""
        plan_id, current = self._current
        self._ended_ns = max(self._now_ns, at_ns)
        at = (self._ended_ns - self._origin_ns) / 1e9 if self._origin_ns is not None else None
        self.plan_end = PlanEnd(end, reason, plan_id, current if revision is None else revision, at)
        if self.phase == "running":
            self.phase = "settling"

    def _fail(self, why: str) -> list[msgspec.Struct]:
        self.errors.append(why)
        self.phase = "done"
        return []

    def _header(self) -> Header:
        return Header(robot=self.robot, seq=0, stamp_ns=self._now_ns)

    def _id(self, what: str) -> str:
        return f"run-{self._tag}-{what}"

    def result(self) -> RunResult:
        """The episode as it stands (complete once :attr:`done`)."""
        s = self.scenario
        judged = [Judgement(*j) for j in evaluate(self.loaded.criteria, self.outcome)] if self.outcome else []
        fired = [
            self._results.get(i) or Fired(self._name(i), type(p.what).__name__)
            for i, p in enumerate(s.perturbations)
        ]
        errors = list(self.errors)
        if self.outcome is not None:
            unanswered = {"not fired": "never fired", "sent": "was sent, and the twin never answered"}
            errors += [
                f"perturbation {f.name} {unanswered[f.status]}" for f in fired if f.status in unanswered
            ]
        elif not errors:
            errors.append("the episode ended without an outcome")
        summary = self.tracker.summary(self._origin_ns or 0)
        missing = {
            "missing_rts": [rt for rt in s.expect.rts if rt not in summary.triggered],
            "missing_policies": [p for p in s.expect.policies if p not in summary.policies],
        }
        ok = (
            self.outcome is not None
            and all(j.ok for j in judged)
            and plan_end_ok(s.success.plan, self.plan_end.end)
            and not errors
        )
        return RunResult(
            scenario=s.name,
            file=str(self.loaded.path),
            mode=self.mode,
            seed=self.seed,
            success=ok,
            outcome={"success": float(self.outcome.success), **self.outcome.measures} if self.outcome else {},
            criteria=judged,
            plan=self.plan_end,
            reactions=summary,
            latency=self.tracker.latencies(),
            perturbations=fired,
            expected=missing,
            errors=errors,
            sim_s=(self._now_ns - (self._origin_ns or 0)) / 1e9,
            wall_s=(self._last_wall_ns - self._started_wall_ns) / 1e9,
        )
