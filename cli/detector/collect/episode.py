"""One recorded execution of a plan in the twin: 100 Hz state vectors, labels, and judged executions.

The plan runs open loop (no reactions) in the services connected in one process (:mod:`cli.loop`).
Every control period gives one sample: the feature vector of the observed state, the label of the step
the executor ran (from its expected state), the sim time. Consecutive samples of one action with one
label are one *execution*; at its end the twin's ground truth (:mod:`services.twin.truth`) judges it
from a snapshot of the privileged state at its start and one at its end. A fault
(:mod:`.faults`) is injected when its step has run the drawn fraction of its planned duration.

With an RT library the reactivity Engine runs in the loop too, watching what the RT monitors alone would
have flagged (method (e) of ``rtamp detector eval``); the runner stays open loop, so its reactions change
nothing. Each execution records the RTs whose monitors triggered (or timed out) during its span.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import msgspec
import numpy as np

from cli.detector.collect.faults import Fault
from cli.detector.collect.tasks import Task, staged
from cli.loop import PERIOD_NS, ROBOT, Loop
from common.errors import RtampError
from common.messages import Action, ExpectedState, Header, Plan, ReactionRequest, Step
from common.messages.reactivity import TRIGGER_EVENTS, ReactionEvent
from common.robot.transforms import pose_to_arrays
from services.detector.errors import DatasetError
from services.detector.features import Features, context_of, features_for
from services.detector.labels import IDLE, label_map, step_name
from services.executor.runner import Runner, RunnerConfig
from services.planner.hybrid import HybridPlanner
from services.reactivity.engine import Engine, EngineConfig
from services.reactivity.instances import rt_of
from services.reactivity.library import Library
from services.twin.sim import Sim
from services.twin.truth import Judged, Snapshot, Truth

__all__ = ["DEFAULT_TIMING", "Episode", "Execution", "Recorder", "Timing"]


class Timing(NamedTuple):
    """Idle sim time before the plan starts and after it ends (s), and how long it may run at most."""

    lead_s: float = 0.3
    settle_s: float = 0.5
    timeout_s: float = 60.0


DEFAULT_TIMING = Timing()


class Execution(NamedTuple):
    """One labelled part of one action: samples ``[start, stop)`` of its episode, and its ground truth."""

    label: str
    action: int
    start: int
    stop: int
    success: bool
    reason: str = ""
    fault: str = ""
    """The kind of the fault injected aiming at this execution, or ``""`` (none, or the twin refused it)."""
    rts: tuple[str, ...] | None = None
    """The RTs whose monitors triggered during it (sorted), or None when no RT monitors ran."""


class Episode(NamedTuple):
    """One recorded episode: (S, F) float32 features, (S,) label indices, (S,) sim times (ns), the
    executions in order, and what it was (JSON-able: task, plan, fault, how the plan ended)."""

    features: np.ndarray
    labels: np.ndarray
    t_ns: np.ndarray
    executions: list[Execution]
    meta: dict[str, Any]


class _Open(NamedTuple):
    key: tuple[int, str]
    start: int
    before: Snapshot


class Recorder:
    """Prepares and records episodes with one Sim, one planner and the features of its robot."""

    def __init__(self, planner: HybridPlanner, *, noise: bool = True, rts: Library | None = None) -> None:
        self.planner = planner
        self.rts = rts
        self.kinematics = planner.kinematics
        self.features: Features = features_for(planner.kinematics.description.name)
        self.noise = noise
        self.sim: Sim | None = None
        self.truth: Truth | None = None

    def header(self) -> Header:
        return Header(robot=ROBOT, seq=0, stamp_ns=self.sim.time_ns)

    def prepare(self, task: Task, *, plan_id: str) -> Plan:
        """The twin reset to ``task``'s scene and seed, its objects moved and settled, and the plan for
        its goal from what is observed; the planner's errors propagate (the caller draws again)."""
        self.sim = staged(task, self.sim, robot=self.kinematics.description.name, noise=self.noise)
        if self.truth is None:
            self.truth = Truth(self.sim)
        header = self.header()
        return self.planner.plan(
            self.sim.observe(header), self.sim.world(header), list(task.goal), header=header, plan_id=plan_id
        )

    def record(self, plan: Plan, *, fault: Fault | None = None, timing: Timing = DEFAULT_TIMING) -> Episode:
        """Run ``plan`` from the prepared state and record it (see the module docstring)."""
        run = _Run(self, plan, fault)
        run.ticks(round(timing.lead_s * 1e9 / PERIOD_NS))
        run.loop.start(plan)
        end = self.sim.time_ns + round(timing.timeout_s * 1e9)
        while run.loop.ended(plan.plan_id) is None and self.sim.time_ns < end:
            run.tick()
        run.ticks(round(timing.settle_s * 1e9 / PERIOD_NS))
        return run.episode()


class _Run:
    """The state of one recording: the loop, the samples so far, the execution open now, the fault."""

    def __init__(self, recorder: Recorder, plan: Plan, fault: Fault | None) -> None:
        self.recorder, self.plan, self.fault = recorder, plan, fault
        self.sim, self.truth = recorder.sim, recorder.truth
        engine = Engine(recorder.rts, EngineConfig(ROBOT)) if recorder.rts is not None else None
        self.loop = Loop(self.sim, Runner(RunnerConfig(mode="open_loop"), recorder.kinematics), engine=engine)
        self.context = context_of(plan.actions)
        self.index = {action.id: i for i, action in enumerate(plan.actions)}
        self.labels = label_map()
        self.vectors: list[np.ndarray] = []
        self.label_ids: list[int] = []
        self.times: list[int] = []
        self.executions: list[Execution] = []
        self.open: _Open | None = None
        self.fire_ns: int | None = None
        self.fired: dict[str, Any] | None = None

    def ticks(self, n: int) -> None:
        for _ in range(n):
            self.tick()

    def tick(self) -> None:
        self._inject_if_due()
        mark = len(self.loop.log)
        self.loop.tick()
        expected = next(
            (m.msg for m in reversed(self.loop.log[mark:]) if isinstance(m.msg, ExpectedState)), None
        )
        if expected is None:
            raise DatasetError(f"tick at {self.loop.sim.time_ns} ns: the executor stated no expected state")
        observed = self.loop.observed
        label = self.labels.label_of(expected.action_name, step_name(expected.action_id, expected.step_id))
        self.vectors.append(self.recorder.features.vector(observed, self.context))
        self.label_ids.append(self.labels.index(label))
        self.times.append(observed.header.stamp_ns)
        key = (self.index[expected.action_id], label) if label != IDLE else None
        self._follow(key)
        self._time_fault(expected)

    def _follow(self, key: tuple[int, str] | None) -> None:
        """Close the open execution when the sample just taken belongs to another, and open that one."""
        if (self.open.key if self.open is not None else None) == key:
            return
        now = self.truth.snapshot()
        if self.open is not None:
            self._close(now, len(self.vectors) - 1)
        self.open = _Open(key, len(self.vectors) - 1, now) if key is not None else None

    def _close(self, after: Snapshot, stop: int) -> None:
        (action_index, label), start, before = self.open
        action = self.plan.actions[action_index]
        steps = _steps_of(action, label)
        verdict = self.truth.judge(_judged(action, label, steps), before, after)
        applied = self.fired is not None and self.fired["applied"]
        aimed = applied and (self.fault.action, self.fault.label) == (action_index, label)
        kind = self.fault.kind if aimed else ""
        rts = self._rts(start, stop)
        self.executions.append(
            Execution(label, action_index, start, stop, verdict.success, verdict.reason, kind, rts)
        )
        self.open = None

    def _rts(self, start: int, stop: int) -> tuple[str, ...] | None:
        """The RTs that triggered while samples ``[start, stop)`` were taken (None without monitors)."""
        if self.recorder.rts is None:
            return None
        since = self.times[start]
        until = self.times[stop] if stop < len(self.times) else self.sim.time_ns + 1
        names: set[str] = set()
        for logged in reversed(self.loop.log):
            if logged.t_ns < since:
                break
            if logged.t_ns < until:
                names.update(_triggered(logged.msg))
        return tuple(sorted(names))

    def _time_fault(self, expected: ExpectedState) -> None:
        fault = self.fault
        if fault is None or self.fire_ns is not None or expected.step_id != fault.step_id:
            return
        step = next(s for a in self.plan.actions for s in a.steps if s.id == fault.step_id)
        self.fire_ns = expected.header.stamp_ns + round(fault.fraction * _duration(step))

    def _inject_if_due(self) -> None:
        if self.fire_ns is None or self.fired is not None or self.sim.time_ns < self.fire_ns:
            return
        self.fired = {"at_s": self.sim.time_ns * 1e-9, "applied": True, "reason": ""}
        try:
            self.sim.inject(self.fault.injection)
        except RtampError as error:
            self.fired.update(applied=False, reason=str(error))

    def episode(self) -> Episode:
        if self.open is not None:
            self._close(self.truth.snapshot(), len(self.vectors))
        ended = self.loop.ended(self.plan.plan_id)
        meta = {
            "plan_id": self.plan.plan_id,
            "actions": [_describe(a) for a in self.plan.actions],
            "context": dict(self.context._asdict()),
            "plan_end": ended.event if ended is not None else "timeout",
            "scene_success": self.loop.outcome().success,
            "fault": _fault_meta(self.fault, self.fired),
        }
        return Episode(
            features=np.asarray(self.vectors, dtype=np.float32).reshape(len(self.vectors), -1),
            labels=np.asarray(self.label_ids, dtype=np.int8),
            t_ns=np.asarray(self.times, dtype=np.int64),
            executions=self.executions,
            meta=meta,
        )


def _triggered(msg: object) -> list[str]:
    """The RTs ``msg`` says triggered: a monitor's trigger or timeout event, a reaction request's triggers."""
    if isinstance(msg, ReactionEvent) and msg.kind in TRIGGER_EVENTS:
        return [rt_of(monitor) for monitor in msg.monitors]
    if isinstance(msg, ReactionRequest):
        return [trigger.rt for trigger in msg.triggers]
    return []


def _steps_of(action: Action, label: str) -> list[Step]:
    labels = label_map()
    return [s for s in action.steps if labels.label_of(action.name, step_name(action.id, s.id)) == label]


def _judged(action: Action, label: str, steps: list[Step]) -> Judged:
    """What the truth judge checks for ``label`` of ``action`` (its steps ``steps``)."""
    roles = label_map().roles
    obj, target = roles.first("object", action.args), roles.first("target", action.args)
    hand = steps[0].arm
    if label == "handover":
        return Judged(label, obj, roles.first("taker", action.args), roles.first("giver", action.args))
    goal = None
    if label == "move" and hand in steps[-1].commanded_ee:
        goal = tuple(float(v) for v in pose_to_arrays(steps[-1].commanded_ee[hand])[0])
    return Judged(label, obj, hand, target=target, goal=goal, lift=action.name == "pick")


def _duration(step: Step) -> int:
    last = step.trajectory.points[-1].t_ns if step.trajectory is not None else 0
    return max(step.duration_ns, last)


def _describe(action: Action) -> str:
    return f"{action.name}({', '.join(action.args.values())})"


def _fault_meta(fault: Fault | None, fired: dict[str, Any] | None) -> dict[str, Any] | None:
    if fault is None:
        return None
    return {
        "kind": fault.kind,
        "action": fault.action,
        "label": fault.label,
        "step": fault.step_id,
        "fraction": fault.fraction,
        "injection": msgspec.to_builtins(fault.injection),
        "fired": fired,
    }
