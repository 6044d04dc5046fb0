"""The scheduler fires perturbations before the plan, at sim times from the plan's acceptance, and on
step events (by step kind, name or id, of an action by name or id, the n-th time, after a delay)."""

from __future__ import annotations

import msgspec

from cli.scenario.schedule import Scheduler
from cli.scenario.schema import Perturbation
from common.messages import (
    Action,
    Header,
    ObservedState,
    Plan,
    PlanEvent,
    PlanUpdate,
    SetEStop,
    Step,
    StepEvent,
)

MS = 1_000_000


def _p(when: dict, name: str = "") -> Perturbation:
    raw = {"what": {"type": "SetEStop", "pressed": True}, "when": when, "name": name}
    return msgspec.convert(raw, Perturbation)


def _h(t_ms: int) -> Header:
    return Header("sim", 0, t_ms * MS)


PLAN = Plan(
    header=_h(0),
    plan_id="p",
    revision=0,
    goal=[],
    actions=[
        Action("a0", "pick", steps=[Step("a0.approach", "transit"), Step("a0.close", "close")]),
        Action("a1", "place", steps=[Step("a1.carry", "transit"), Step("a1.open", "open")]),
    ],
)


def _obs(t_ms: int) -> ObservedState:
    return ObservedState(_h(t_ms))


def _step(t_ms: int, action: str, step: str, event: str = "finished", plan: str = "p") -> StepEvent:
    return StepEvent(_h(t_ms), plan, 0, action, step, event)


def _accepted(t_ms: int) -> PlanEvent:
    return PlanEvent(_h(t_ms), "p", 0, "accepted")


def _fired(scheduler: Scheduler, messages) -> list[tuple[int, int]]:
    """(message index, perturbation index) for each firing."""
    return [(i, d.index) for i, msg in enumerate(messages) for d in scheduler.handle(msg)]


def test_before_plan_ones_fire_once_before_anything_else():
    s = Scheduler([_p({"before_plan": True}), _p({"at_s": 0.0})])
    assert [d.index for d in s.before_plan()] == [0]
    assert s.before_plan() == []
    assert s.pending == [1]


def test_at_s_counts_sim_time_from_the_plans_acceptance_not_from_the_episode_start():
    s = Scheduler([_p({"at_s": 0.5})])
    messages = [_obs(3000), _obs(4000), PLAN, _accepted(4000), _obs(4490), _obs(4500), _obs(4510)]
    assert _fired(s, messages) == [(5, 0)]


def test_after_a_step_kind_of_an_action_name_fires_on_that_event_only():
    s = Scheduler([_p({"after": {"action": "pick", "step": "close"}})])
    messages = [
        PLAN,
        _accepted(0),
        _step(100, "a0", "a0.close", "started"),
        _step(200, "a1", "a1.open", "finished"),
        _step(500, "a0", "a0.close", "finished"),
    ]
    assert _fired(s, messages) == [(4, 0)]


def test_a_step_matches_by_kind_name_or_id_and_an_action_by_id():
    by_kind = _p({"after": {"step": "transit"}})
    by_id = _p({"after": {"step": "a1.carry", "event": "started"}})
    by_action_id = _p({"after": {"action": "a1", "step": "open"}})
    s = Scheduler([by_kind, by_id, by_action_id])
    messages = [
        PLAN,
        _accepted(0),
        _step(10, "a0", "a0.approach", "finished"),
        _step(20, "a1", "a1.carry", "started"),
        _step(30, "a1", "a1.open", "finished"),
    ]
    assert _fired(s, messages) == [(2, 0), (3, 1), (4, 2)]


def test_a_delay_fires_on_the_first_observed_state_at_or_after_event_plus_delay():
    s = Scheduler([_p({"after": {"step": "close"}, "delay_s": 0.25})])
    messages = [
        PLAN,
        _accepted(0),
        _step(1000, "a0", "a0.close"),
        _obs(1010),
        _obs(1240),
        _obs(1250),
        _obs(1260),
    ]
    assert _fired(s, messages) == [(5, 0)]


def test_the_nth_occurrence_waits_for_that_many_matches():
    s = Scheduler([_p({"after": {"step": "transit", "occurrence": 2}})])
    messages = [PLAN, _accepted(0), _step(10, "a0", "a0.approach"), _step(20, "a1", "a1.carry")]
    assert _fired(s, messages) == [(3, 0)]


def test_steps_of_an_updated_plan_are_known_by_their_kind():
    update = PlanUpdate(
        header=_h(0),
        request_id="r",
        policy="symb.replan",
        plan_id="p",
        base_revision=0,
        revision=1,
        from_action="a1",
        from_step="a1.carry",
        actions=[Action("a1", "handover", steps=[Step("a1.bring", "transit"), Step("a1.close", "close")])],
    )
    s = Scheduler([_p({"after": {"action": "handover", "step": "close"}})])
    assert _fired(s, [PLAN, _accepted(0), update, _step(100, "a1", "a1.close")]) == [(3, 0)]


def test_each_perturbation_fires_once_and_the_due_one_carries_why():
    s = Scheduler([_p({"at_s": 0.1}, name="press")])
    assert _fired(s, [PLAN, _accepted(0), _obs(100), _obs(200)]) == [(2, 0)]
    s = Scheduler([_p({"after": {"step": "close"}, "delay_s": 0.1})])
    s.handle(PLAN)
    s.handle(_step(0, "a0", "a0.close"))
    (due,) = s.handle(_obs(100))
    assert due.why == "step a0.close finished + 0.1 s"
    assert due.perturbation.what == SetEStop(True)
    assert s.pending == []
