"""The e-stop through the estop RT: the reactivity Engine sees it in the observed state and requests
``exec.halt``; the arms stop at once, nothing moves while it is pressed (the halt is latched), and once it
is released the halt's cause clears, the interrupted step carries on and the task completes."""

from __future__ import annotations

from common.messages import ReactionRequest, SetEStop
from common.messages.reactivity import ReactionEvent
from tests.services.executor.test_between_steps import run_until_started

STOP_WITHIN_NS = 20_000_000
PRESSED_S = 1.0
SETTLE_NS = 300_000_000
"""The servos take the arm's momentum out within this much of the command stopping."""


def test_an_estop_during_a_reach_stops_the_arms_within_20_ms_holds_them_and_the_task_then_completes(
    plan_for, make_loop
):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive", engine=True)
    loop.start(plan)
    run_until_started(loop, "a0.reach")
    loop.run_for(0.6)
    loop.inject(SetEStop(True))
    loop.tick()
    shown = loop.observed
    assert shown.estop
    loop.run_for(PRESSED_S)
    assert loop.runner.status.state == "halted"
    (halt,) = [r for r in loop.of(ReactionRequest) if r.policy == "exec.halt"]
    loop.inject(SetEStop(False))
    released_ns = loop.now_ns
    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 30.0)
    loop.run_for(0.5)

    pressed_ns = shown.header.stamp_ns
    stop_ns = loop.last_change_ns(pressed_ns, released_ns) - pressed_ns
    assert stop_ns <= STOP_WITHIN_NS, f"the command still changed {stop_ns / 1e6:.0f} ms after the sample"
    assert loop.last_change_ns(0, pressed_ns) > pressed_ns - 20_000_000, "the arm was moving when pressed"
    assert loop.max_joint_speed(pressed_ns + SETTLE_NS, released_ns) < 0.01, "nothing moves while pressed"
    resolved = [e for e in loop.of(ReactionEvent) if e.kind == "resolved" and e.request_id == halt.request_id]
    assert resolved, "the halt cleared when the e-stop was released"
    assert loop.ended(plan.plan_id).event == "finished"
    outcome = loop.outcome()
    assert outcome.success, outcome.measures
