"""The pending reaction: escalation up the ladders, supersede, merge, and how each policy resolves."""

from __future__ import annotations

from common.messages import SEVERITY, PlanUpdateResult
from services.reactivity.reactions import Reactions
from tests.services.reactivity.builders import (
    MS,
    applied,
    expected,
    header,
    not_applicable,
    requests,
    step_event,
)
from tests.services.reactivity.test_selection import rung

EXP = expected()


def _start(*rungs) -> tuple[Reactions, object]:
    rx = Reactions("sim", reply_timeout_s=2.0)
    (req,) = requests(rx.select(list(rungs), EXP, 0).messages)
    return rx, req


def test_not_applicable_walks_every_rung_then_teleop():
    rx, req = _start(rung("a", "geom.adapt", "geom.replan"))
    seen = [req.policy]
    while req.policy != "teleop.error" and len(seen) < 5:
        (req,) = requests(rx.on_policy_result(not_applicable(req), EXP, MS).messages)
        seen.append(req.policy)
    assert seen == ["geom.adapt", "geom.replan", "teleop.error"]
    assert req.attempt == 2 and "not applicable: no solution" in req.reason


def test_a_merged_request_escalates_to_the_highest_next_rung_of_its_monitors():
    rx, req = _start(rung("a", "geom.adapt", "geom.replan"), rung("b", "geom.adapt", "teleop.error"))
    (nxt,) = requests(rx.on_policy_result(not_applicable(req), EXP, MS).messages)
    assert nxt.policy == "teleop.error"
    assert {t.monitor_id: t.policy for t in nxt.triggers} == {"a": "geom.replan", "b": "teleop.error"}


def test_a_more_severe_selection_supersedes_and_a_less_or_equally_severe_one_merges():
    rx, first = _start(rung("a"))
    res = rx.select([rung("b")], EXP, MS)
    assert requests(res.messages) == [] and [e.kind for e in res.messages] == ["merged"]
    res = rx.select([rung("c", "symb.replan")], EXP, 2 * MS)
    (second,) = requests(res.messages)
    assert second.policy == "symb.replan" and second.supersedes == first.request_id
    assert {t.monitor_id for t in second.triggers} == {"a", "b", "c"}
    assert rx.on_policy_result(not_applicable(first), EXP, 3 * MS).messages == []


def test_only_the_executors_applied_resolves_a_planner_policy_and_rearms_its_monitors():
    rx, req = _start(rung("a"), rung("b"))
    assert rx.on_sample(EXP, MS, lambda _m: True).rearm == []
    res = rx.on_update_result(applied(req), EXP, 2 * MS)
    assert sorted(res.rearm) == ["a", "b"] and rx.pending is None
    assert [e.kind for e in res.messages] == ["resolved"]


def test_a_refused_update_escalates():
    rx, req = _start(rung("a"))
    refused = PlanUpdateResult(
        header=header(), request_id=req.request_id, plan_id="p1", revision=1, status="refused", reason="stale"
    )
    (nxt,) = requests(rx.on_update_result(refused, EXP, MS).messages)
    assert nxt.policy == "geom.replan" and "update refused: stale" in nxt.reason


def test_a_silent_planner_counts_as_not_applicable_after_the_reply_timeout():
    rx, _req = _start(rung("a"))
    assert requests(rx.on_sample(EXP, 1_999 * MS, lambda _m: True).messages) == []
    (nxt,) = requests(rx.on_sample(EXP, 2_000 * MS, lambda _m: True).messages)
    assert nxt.policy == "geom.replan" and "no answer within 2 s" in nxt.reason


def test_a_halt_resolves_when_its_cause_is_clear_and_step_complete_when_its_step_ends():
    rx, _ = _start(rung("estop", "exec.halt"), rung("a"))
    assert rx.on_sample(EXP, MS, lambda m: m != "estop").rearm == []
    assert sorted(rx.on_sample(EXP, 2 * MS, lambda m: m == "estop").rearm) == ["a", "estop"]
    rx, _ = _start(rung("d", "step.complete"))
    assert rx.on_step_event(step_event("other"), MS).rearm == []
    assert rx.on_step_event(step_event("s1", "preempted"), MS).rearm == ["d"]


def test_teleop_resolves_when_the_plan_moves_on():
    rx, _ = _start(rung("a", "teleop.error"))
    assert rx.on_sample(EXP, MS, lambda _m: True).rearm == []
    assert rx.on_sample(expected(step="s2"), 2 * MS, lambda _m: True).rearm == ["a"]


def _ids(plan: str, escalations: int) -> list[str]:
    """The ids of one request and its escalations about ``plan``, requested at 5 ms."""
    rx, exp = Reactions("sim", reply_timeout_s=2.0), expected(plan=plan)
    ladder = rung("a", "geom.adapt", "geom.replan", "symb.replan")
    (req,) = requests(rx.select([ladder], exp, 5 * MS).messages)
    ids = [req.request_id]
    for i in range(escalations):
        (req,) = requests(rx.on_policy_result(not_applicable(req), exp, (6 + i) * MS).messages)
        ids.append(req.request_id)
    return ids


def test_request_ids_count_per_plan_so_the_same_inputs_give_the_same_ids_and_plans_never_share_one():
    first = _ids("plan-a", 2)
    assert first == ["rx1-plan-a", "rx2-plan-a", "rx3-plan-a"]
    assert _ids("plan-a", 2) == first, "a fresh service fed the same messages mints the same ids"
    assert not set(_ids("plan-b", 2)) & set(first)
    rx = Reactions("sim", reply_timeout_s=2.0)
    (idle,) = requests(rx.select([rung("estop", "exec.halt")], expected(plan=""), 7 * MS).messages)
    assert idle.request_id == "rx1-idle-7000000", "outside a plan, the sim time tells requests apart"


def test_severity_order_is_the_papers():
    assert sorted(SEVERITY, key=SEVERITY.get) == [
        "step.complete", "geom.adapt", "geom.replan", "symb.replan", "teleop.error", "exec.halt"
    ]  # fmt: skip
