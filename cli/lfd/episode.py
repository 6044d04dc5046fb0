"""One run of a learned task on a stack, as a state machine fed the stack's messages (no bus in here).

The same protocol as a scenario episode (:mod:`cli.scenario.episode`), with the planner's part played
by the learned task:

1. ``reset``: an ``EpisodeRequest`` resets the twin to the scene and seed; its ``Outcome`` answers;
2. ``placing``: the new task's ``MoveObject`` injections, each answered;
3. ``settling_objects``: observed states until :data:`~cli.detector.collect.tasks.SETTLE_S` after the
   last answer (moved objects
   come to rest), then the plan of DMP-controlled actions is made from the latest observed state (its
   free motion checked against the world description's objects) and published as the planner
   publishes plans;
4. ``running``: the executor's plan events until the plan ends; the detector's final verdicts are kept;
5. ``settling``, ``measuring``: ``settle_s`` of sim time, then an ``EpisodeRequest`` for the outcome.
"""

from __future__ import annotations

import uuid
from typing import Any

import msgspec

from cli.detector.collect.tasks import SETTLE_S, Task
from cli.lfd.scene import scene_check
from common.messages import (
    PLAN_ENDS,
    CommandResult,
    DetectorVerdict,
    EpisodeRequest,
    Header,
    Injection,
    InjectionResult,
    ObservedState,
    Outcome,
    PlanEvent,
    WorldDescription,
)
from common.robot import Kinematics
from services.detector.lfd import LearnedTask, LfdError, plan_for

__all__ = ["LfdEpisode"]


class LfdEpisode:
    """Feed it every message (:meth:`handle`); publish what it returns; :attr:`done` when over."""

    def __init__(
        self,
        learned: LearnedTask,
        task: Task,
        kinematics: Kinematics,
        *,
        robot: str = "sim",
        settle_s: float = 0.5,
        timeout_s: float = 60.0,
    ) -> None:
        self.learned, self.task, self.kinematics, self.robot = learned, task, kinematics, robot
        self.settle_ns, self.timeout_ns = round(settle_s * 1e9), round(timeout_s * 1e9)
        self.tag = f"lfd-{uuid.uuid4().hex[:8]}"
        """Unique per episode: its plan id must be new to the detector and the executor, which keep what
        they learnt of a plan id (its feature context, its steps) for the id."""
        self.phase = "reset"
        self.now_ns = 0
        self.plan_id = f"{self.tag}-plan"
        self.pending: set[str] = set()
        self.placed_ns = 0
        self.started_ns: int | None = None
        self.ended_ns = 0
        self.plan_end = ""
        self.reason = ""
        self.world: WorldDescription | None = None
        self.verdicts: list[DetectorVerdict] = []
        self.outcome: Outcome | None = None
        self.errors: list[str] = []

    @property
    def done(self) -> bool:
        return self.phase == "done"

    def start(self) -> list[msgspec.Struct]:
        return [
            EpisodeRequest(
                self._header(), f"{self.tag}-reset", "reset", scene=self.task.scene, seed=self.task.seed
            )
        ]

    def handle(self, msg: msgspec.Struct) -> list[msgspec.Struct]:
        if self.done:
            return []
        if isinstance(msg, ObservedState):
            self.now_ns = msg.header.stamp_ns
        if isinstance(msg, WorldDescription):
            self.world = msg
        if isinstance(msg, DetectorVerdict) and msg.final and msg.plan_id == self.plan_id:
            self.verdicts.append(msg)
        return getattr(self, f"_{self.phase}")(msg)

    def give_up(self, why: str) -> None:
        if not self.done:
            self.errors.append(why)
            self.phase = "done"

    # -- phases -----------------------------------------------------------------------------------

    def _reset(self, msg: msgspec.Struct) -> list[msgspec.Struct]:
        if isinstance(msg, CommandResult) and msg.command_id == f"{self.tag}-reset":
            return self._fail(f"the twin refused the reset: {msg.reason}")
        if isinstance(msg, Outcome) and msg.request_id == f"{self.tag}-reset":
            self.phase, self.now_ns = "placing", 0
            out = []
            for i, move in enumerate(self.task.moves):
                request = f"{self.tag}-move{i}"
                self.pending.add(request)
                out.append(Injection(self._header(), request, move))
            return out
        return []

    def _placing(self, msg: msgspec.Struct) -> list[msgspec.Struct]:
        if isinstance(msg, InjectionResult) and msg.request_id in self.pending:
            if msg.status != "applied":
                return self._fail(f"the twin refused moving an object: {msg.reason}")
            self.pending.discard(msg.request_id)
            self.placed_ns = max(self.placed_ns, msg.header.stamp_ns)
            if not self.pending:
                self.phase = "settling_objects"
        return []

    def _settling_objects(self, msg: msgspec.Struct) -> list[msgspec.Struct]:
        settled = isinstance(msg, ObservedState) and msg.header.stamp_ns >= self.placed_ns + round(
            SETTLE_S * 1e9
        )
        if not settled or self.world is None:
            return []
        collides = scene_check(msg, self.world, self.kinematics)
        try:
            plan = plan_for(
                self.learned,
                msg,
                self.kinematics,
                plan_id=self.plan_id,
                header=self._header(),
                collides=collides,
            )
        except LfdError as error:
            self.plan_end = "not planned"
            return self._fail(f"no plan for the new placement: {error}")
        self.phase = "planned"
        return [plan]

    def _planned(self, msg: msgspec.Struct) -> list[msgspec.Struct]:
        if isinstance(msg, PlanEvent) and msg.plan_id == self.plan_id:
            if msg.event == "refused":
                self.plan_end, self.reason = "refused", msg.reason
                return self._fail(f"the executor refused the plan: {msg.reason}")
            if msg.event == "accepted":
                self.started_ns, self.phase = msg.header.stamp_ns, "running"
        return []

    def _running(self, msg: msgspec.Struct) -> list[msgspec.Struct]:
        if isinstance(msg, PlanEvent) and msg.plan_id == self.plan_id and msg.event in PLAN_ENDS:
            self.plan_end, self.reason = msg.event, msg.reason
            self.ended_ns, self.phase = max(self.now_ns, msg.header.stamp_ns), "settling"
        elif isinstance(msg, ObservedState) and self.now_ns - self.started_ns > self.timeout_ns:
            self.plan_end, self.reason = "timeout", f"no end within {self.timeout_ns / 1e9:g} s of sim time"
            self.ended_ns, self.phase = self.now_ns, "settling"
        return []

    def _settling(self, msg: msgspec.Struct) -> list[msgspec.Struct]:
        if isinstance(msg, ObservedState) and self.now_ns >= self.ended_ns + self.settle_ns:
            self.phase = "measuring"
            return [EpisodeRequest(self._header(), f"{self.tag}-outcome", "outcome")]
        return []

    def _measuring(self, msg: msgspec.Struct) -> list[msgspec.Struct]:
        if isinstance(msg, Outcome) and msg.request_id == f"{self.tag}-outcome":
            self.outcome, self.phase = msg, "done"
        return []

    def _fail(self, why: str) -> list[msgspec.Struct]:
        self.errors.append(why)
        self.phase = "done"
        return []

    def _header(self) -> Header:
        return Header(robot=self.robot, seq=0, stamp_ns=self.now_ns)

    # -- the result -------------------------------------------------------------------------------

    def result(self) -> dict[str, Any]:
        """What happened: success (the scene's criterion, the plan finished, no error), the outcome's
        measures, how the plan ended, the final verdicts by (action id, label), the sim time taken."""
        outcome = self.outcome
        success = outcome is not None and outcome.success and self.plan_end == "finished" and not self.errors
        return {
            "success": success,
            "outcome": {"success": float(outcome.success), **outcome.measures} if outcome else {},
            "plan": {"id": self.plan_id, "end": self.plan_end, "reason": self.reason},
            "verdicts": [
                {
                    "action_id": v.action_id,
                    "label": v.label,
                    "success": v.success,
                    "failure": v.failure,
                    "available": v.available,
                    "model": v.model,
                }
                for v in self.verdicts
            ],
            "sim_s": (self.ended_ns - self.started_ns) / 1e9 if self.started_ns is not None else 0.0,
            "errors": list(self.errors),
        }
