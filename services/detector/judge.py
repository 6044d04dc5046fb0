"""The detector's domain, bus-free: the running execution's samples in, verdicts out.

:meth:`Judge.handle` takes the messages the service subscribes to (plans, observed and expected states,
step and plan events) and returns the :class:`DetectorVerdict` s to publish, the way the reactivity
Engine and the executor's Runner do, so it is tested by feeding it a list of messages.

A sample is what the data collector records (``cli/detector/collect/episode.py``): the feature vector of
the observed state at sim time t, labelled with the step of the executor's expected state for that same
t (the expected state answers the observed one, so the two are paired by their stamp, whichever arrives
first). The feature context is the plan's (:func:`~.features.context_of` of its actions, fixed for the
plan id, as the collector fixes it for a whole plan). An *execution* is consecutive samples of one
action with one label (i8: the unit the detector judges); it ends when its last step finishes (the
step event; the action's next step, by the plan or the update that brought it, has another label, or
there is none), when the next sample has another action or label (or none: idle), when its step fails
or is preempted, when its plan ends, or when the twin's clock goes back (a new episode). Ending on the
step event gives the same samples as ending on the next sample, and does not wait for one: an executor
that holds the finished action until its verdict comes gets it.

At its end an execution is judged once (``final``) on its own last ``window`` samples, padded at the
front with its first (:func:`~.windows.last_window`, the last window
:func:`~.windows.sliding_windows` cuts, what training and evaluation judge:
:func:`~.examples.execution_end_windows`), each with its object's displacement since that first sample
(:func:`~.inputs.execution_inputs`); while it runs, every ``live_period_s`` of sim time, on the window
so far (``final=False``).

Without a model (``bundle`` None), or for a plan it never saw (no feature context), an execution's end
still gives a verdict, ``available=False`` with both probabilities 0, so a waiting executor and the RTs
know there is no judgement; no live ones are sent then. A step the label map does not know is not
judged either. What could not be judged is reported in :attr:`Judge.problems` while its plan runs (the
service's health is degraded meanwhile): a problem is its plan's, and goes when the plan ends.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict, deque
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import msgspec
import numpy as np

from common.messages import (
    PLAN_ENDS,
    Action,
    DetectorVerdict,
    ExpectedState,
    Header,
    ObservedState,
    Plan,
    PlanEvent,
    PlanUpdate,
    StepEvent,
)
from services.detector.config import DETECT_LABELS
from services.detector.errors import CheckpointError
from services.detector.features import FeatureContext, Features, context_of, features_for
from services.detector.inputs import execution_inputs
from services.detector.labels import IDLE, LabelError, label_map, step_name
from services.detector.paths import DEFAULT_SOURCE, Source
from services.detector.windows import last_window

if TYPE_CHECKING:
    from services.detector.bundle import Bundle
    from services.detector.models import DetectModel

__all__ = ["ENDING_STEP_EVENTS", "Judge", "JudgeConfig"]

ENDING_STEP_EVENTS = frozenset({"failed", "preempted"})
"""Step events that end the running execution (a finished step ends it only if the label changes)."""
_FAILURE, _SUCCESS = DETECT_LABELS.index("failure"), DETECT_LABELS.index("success")
_KEEP = 16
"""Unpaired observed / expected states kept (by stamp) while the other half is on its way."""
_PLANS = 32
"""Plans whose feature context is kept (the executor runs one; a few may be in flight)."""
_ACTIONS = 512
"""Actions whose step ids are kept (of the plans and updates seen last)."""
_PROBLEMS = 8
"""Plans whose problems are kept (one that never ends, its events lost, ages out)."""


class JudgeConfig(NamedTuple):
    """The robot the verdicts are for (the bus's name), which fine-tuned models judge (bundle source), the
    live rate."""

    robot: str = "sim"
    source: Source = DEFAULT_SOURCE
    live_period_s: float = 0.1


DEFAULT_CONFIG = JudgeConfig()

Key = tuple[str, str, str]
"""(plan id, action id, label): which execution a sample belongs to."""


@dataclasses.dataclass
class _Execution:
    key: Key
    action_name: str
    context: FeatureContext | None
    model: DetectModel | None
    version: str
    next_live_ns: int
    samples: deque[np.ndarray]
    """The last samples, as many as the model's window: all a verdict reads (padding needs the first
    sample only while there are fewer)."""
    first: np.ndarray | None = None
    """The execution's first sample: where its object started (:mod:`.inputs`)."""
    last_ns: int = 0

    @property
    def judged(self) -> bool:
        return self.model is not None and self.context is not None


class Judge:
    """Executions from the message stream, judged by ``bundle``'s models (module docstring).

    ``bundle`` is loaded for ``robot_model``'s state vector (``load_bundle(features=...)`` says how one
    differs); one for another is refused.
    """

    def __init__(
        self, bundle: Bundle | None, config: JudgeConfig = DEFAULT_CONFIG, *, robot_model: str = "openarm"
    ) -> None:
        self.bundle, self.config = bundle, config
        if bundle is not None:  # torch, with the models: a judge without a bundle never imports it
            from services.detector.models import probabilities

            self._probabilities = probabilities
        self.features: Features = features_for(robot_model)
        if bundle is not None and bundle.features != tuple(self.features.names):
            raise CheckpointError(
                f"{bundle.path}: its models read other features than {robot_model}'s state vector "
                f"(load it with load_bundle(features=features_for({robot_model!r}).names) to see which)"
            )
        self._live_ns = round(config.live_period_s * 1e9)
        self._contexts: OrderedDict[str, FeatureContext] = OrderedDict()
        self._steps: OrderedDict[tuple[str, str], tuple[str, ...]] = OrderedDict()
        self._observed: OrderedDict[int, ObservedState] = OrderedDict()
        self._expected: OrderedDict[int, ExpectedState] = OrderedDict()
        self._open: _Execution | None = None
        self._ended: Key | None = None
        self._problems: OrderedDict[str, dict[str, None]] = OrderedDict()
        self.last_sample_ns = -1
        """Sim time of the last sample taken (an observed state paired with its expected state)."""

    @property
    def problems(self) -> list[str]:
        """What could not be judged in the plans running, once each, by plan (the one with the latest
        problem last; the service's health shows them); a plan's go when it ends."""
        return [problem for plan in self._problems.values() for problem in plan]

    def handle(self, msg: msgspec.Struct) -> list[DetectorVerdict]:
        """Take one message; the verdicts it causes, in order (none for a message the judge ignores)."""
        if isinstance(msg, ObservedState):
            return self._on_observed(msg)
        if isinstance(msg, ExpectedState):
            return self._on_expected(msg)
        if isinstance(msg, Plan):
            self._remember(msg)
        elif isinstance(msg, PlanUpdate):
            self._remember_steps(msg.plan_id, msg.actions)
        elif isinstance(msg, StepEvent) and msg.event == "finished":
            return self._end_if(lambda key: key[:2] == (msg.plan_id, msg.action_id) and self._last(key, msg))
        elif isinstance(msg, StepEvent) and msg.event in ENDING_STEP_EVENTS:
            return self._end_if(lambda key: key[:2] == (msg.plan_id, msg.action_id))
        elif isinstance(msg, PlanEvent) and msg.event in PLAN_ENDS:
            self._problems.pop(msg.plan_id, None)
            return self._end_if(lambda key: key[0] == msg.plan_id)
        return []

    # -- inputs -----------------------------------------------------------------------------------

    def _remember(self, plan: Plan) -> None:
        if plan.plan_id not in self._contexts:
            self._contexts[plan.plan_id] = context_of(plan.actions)
            while len(self._contexts) > _PLANS:
                self._contexts.popitem(last=False)
        self._remember_steps(plan.plan_id, plan.actions)

    def _remember_steps(self, plan_id: str, actions: list[Action]) -> None:
        for action in actions:
            self._steps[(plan_id, action.id)] = tuple(s.id for s in action.steps)
            self._steps.move_to_end((plan_id, action.id))
        while len(self._steps) > _ACTIONS:
            self._steps.popitem(last=False)

    def _last(self, key: Key, finished: StepEvent) -> bool:
        """Whether ``finished`` ends execution ``key``: its action's next step has another label, or
        there is none (False when the action's steps are unknown: the next sample tells)."""
        steps = self._steps.get(key[:2], ())
        if finished.step_id not in steps:
            return False
        after = steps[steps.index(finished.step_id) + 1 :]
        if not after:
            return True
        try:
            return label_map().label_of(self._open.action_name, step_name(key[1], after[0])) != key[2]
        except LabelError:
            return True

    def _on_observed(self, obs: ObservedState) -> list[DetectorVerdict]:
        stamp = obs.header.stamp_ns
        out: list[DetectorVerdict] = []
        if stamp < max(self.last_sample_ns, *self._observed.keys(), -1):
            out += self._close()  # the twin's clock went back: a new episode; what ran ended with the old
            self._observed.clear()
            self._expected.clear()
            self._problems.clear()  # the old episode's; one that persists is found again
            self._ended, self.last_sample_ns = None, -1
        elif stamp <= self.last_sample_ns:
            return out  # re-sent by a waiting lockstep twin: sampled once
        expected = self._expected.pop(stamp, None)
        if expected is not None:
            return out + self._sample(obs, expected)
        _keep(self._observed, stamp, obs)
        return out

    def _on_expected(self, exp: ExpectedState) -> list[DetectorVerdict]:
        stamp = exp.header.stamp_ns
        obs = self._observed.pop(stamp, None)
        if obs is not None:
            return self._sample(obs, exp)
        if stamp > self.last_sample_ns:
            _keep(self._expected, stamp, exp)
        return []

    # -- executions -------------------------------------------------------------------------------

    def _sample(self, obs: ObservedState, exp: ExpectedState) -> list[DetectorVerdict]:
        stamp = self.last_sample_ns = obs.header.stamp_ns
        for older in [s for s in self._observed if s < stamp]:
            del self._observed[older]
        key = self._key(exp)
        out = self._close() if self._open is not None and self._open.key != key else []
        if key != self._ended:
            self._ended = None
        if key is None or key == self._ended:
            return out
        if self._open is None:
            self._open = self._start(key, exp.action_name, stamp)
        ex = self._open
        ex.last_ns = stamp
        if ex.judged:
            sample = self.features.vector(obs, ex.context)
            if ex.first is None:
                ex.first = sample
            ex.samples.append(sample)
            if stamp >= ex.next_live_ns:
                ex.next_live_ns = stamp + self._live_ns
                out.append(self._verdict(ex, final=False))
        return out

    def _key(self, exp: ExpectedState) -> Key | None:
        if not (exp.action_id and exp.step_id):
            return None  # no step runs (an action with no step: an executor between its steps)
        try:
            label = label_map().label_of(exp.action_name, step_name(exp.action_id, exp.step_id))
        except LabelError as error:
            self._problem(exp.plan_id, f"not judged: {error}")
            return None
        return None if label == IDLE else (exp.plan_id, exp.action_id, label)

    def _start(self, key: Key, action_name: str, stamp: int) -> _Execution:
        plan_id, _, label = key
        context = self._contexts.get(plan_id)
        model, version = (None, "") if self.bundle is None else self.bundle.judge(label, self.config.source)
        if context is None and self.bundle is not None:
            self._problem(
                plan_id,
                f"not judged: plan {plan_id!r} was never seen (sent before the detector started?), "
                "so its feature context is unknown",
            )
        window = 0 if model is None else model.config.window
        return _Execution(
            key, action_name, context, model, version, stamp + self._live_ns, deque(maxlen=window)
        )

    def _problem(self, plan_id: str, problem: str) -> None:
        self._problems.setdefault(plan_id, {}).setdefault(problem)
        self._problems.move_to_end(plan_id)
        while len(self._problems) > _PROBLEMS:
            self._problems.popitem(last=False)

    def _end_if(self, matches: Callable[[Key], bool]) -> list[DetectorVerdict]:
        if self._open is None or not matches(self._open.key):
            return []
        self._ended = self._open.key
        return self._close()

    def _close(self) -> list[DetectorVerdict]:
        ex, self._open = self._open, None
        return [] if ex is None else [self._verdict(ex, final=True)]

    def _verdict(self, ex: _Execution, *, final: bool) -> DetectorVerdict:
        plan_id, action_id, label = ex.key
        header = Header(robot=self.config.robot, seq=0, stamp_ns=ex.last_ns)
        if not ex.judged or not ex.samples:
            return DetectorVerdict(
                header,
                plan_id,
                action_id,
                ex.action_name,
                0.0,
                0.0,
                final=final,
                label=label,
                available=False,
            )
        window = last_window(ex.samples, ex.model.config.window)[0]
        p = self._probabilities(ex.model, execution_inputs(window, self.features.names, ex.first)[None])[0]
        return DetectorVerdict(
            header,
            plan_id,
            action_id,
            ex.action_name,
            success=_probability(p[_SUCCESS]),
            failure=_probability(p[_FAILURE]),
            model=ex.version,
            final=final,
            label=label,
        )


def _probability(value: float) -> float:
    """A float32 softmax output as a probability the message accepts (rounding can leave [0, 1])."""
    return min(max(float(value), 0.0), 1.0)


def _keep(buffer: OrderedDict, stamp: int, msg: msgspec.Struct) -> None:
    buffer[stamp] = msg
    while len(buffer) > _KEEP:
        buffer.popitem(last=False)
