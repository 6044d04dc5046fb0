"""``teleop.error``: the executor pauses the arms and asks an operator (what failed, what was tried); the
answer resumes the step where it stopped, skips the rest of the action, or aborts the plan."""

from __future__ import annotations

from cli.loop import Loop
from common.messages import OperatorAnswer, OperatorRequest, ReactionRequest
from tests.services.executor.test_between_steps import run_until_started

PAUSE_S = 1.0


def teleop_error(loop: Loop, reason: str) -> ReactionRequest:
    """The reactivity service's last resort, about the step running now."""
    status = loop.runner.status
    return ReactionRequest(
        loop.header(), "rx-teleop", "teleop.error", status.plan_id, status.revision,
        status.action_id, status.step_id, reason=reason,
    )  # fmt: skip


def paused_mid_reach(plan, loop: Loop) -> OperatorRequest:
    loop.start(plan)
    run_until_started(loop, "a0.reach")
    loop.run_for(0.5)
    loop.send(teleop_error(loop, "in_hand exhausted its ladder"))
    loop.tick()
    (request,) = loop.of(OperatorRequest)
    return request


def test_teleop_error_pauses_the_arms_and_a_resume_carries_the_step_on_to_the_outcome(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive")
    request = paused_mid_reach(plan, loop)
    assert request.what_failed == "in_hand exhausted its ladder" and request.tried == ["teleop.error"]
    assert (request.plan_id, request.action_id, request.step_id) == (plan.plan_id, "a0", "a0.reach")
    status = loop.runner.status
    assert status.state == "paused" and status.operator_request == request
    paused_ns = loop.now_ns
    loop.run_for(PAUSE_S)
    assert loop.last_change_ns(paused_ns, loop.now_ns) <= paused_ns, "nothing moves while paused"

    loop.send(OperatorAnswer(loop.header(), request.request_id, "resume", "tester"))
    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 30.0)
    loop.run_for(0.5)
    assert loop.ended(plan.plan_id).event == "finished"
    reach = [e.event for e in loop.step_events() if e.step_id == "a0.reach"]
    assert reach == ["started", "finished"], "the same step carried on"
    outcome = loop.outcome()
    assert outcome.success, outcome.measures


def test_an_abort_ends_the_plan_and_the_arms_stay_where_they_are(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive")
    request = paused_mid_reach(plan, loop)
    loop.send(OperatorAnswer(loop.header(), request.request_id, "abort"))
    loop.tick()
    aborted_ns = loop.now_ns
    loop.run_for(PAUSE_S)
    assert loop.ended(plan.plan_id).event == "aborted"
    assert loop.step_events()[-1].event == "preempted" and loop.runner.status.state == "aborted"
    assert loop.last_change_ns(aborted_ns - 20_000_000, loop.now_ns) < aborted_ns


def test_a_skip_drops_the_rest_of_the_action_and_the_next_action_starts(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive")
    request = paused_mid_reach(plan, loop)
    loop.send(OperatorAnswer(loop.header(), request.request_id, "skip"))
    loop.tick()
    loop.tick()
    started = [e.step_id for e in loop.step_events("started")]
    assert started[-1] == plan.actions[1].steps[0].id and "a0.close" not in started
    assert loop.runner.status.state == "running"
