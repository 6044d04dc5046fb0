"""The fail-safe: in ``reactive`` mode no motion without the reactivity service's monitors. When its
liveliness goes the arms hold and the executor says why; when it comes back the run carries on."""

from __future__ import annotations

from services.executor.runner import NO_REACTIVITY
from tests.services.executor.test_between_steps import run_until_started

GONE_S = 1.0


def test_losing_the_reactivity_service_holds_the_robot_and_its_return_resumes_the_run(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive", engine=True)
    loop.start(plan)
    run_until_started(loop, "a1.carry")
    loop.run_for(0.4)
    loop.peer("reactivity", False)
    lost_ns = loop.now_ns
    status = loop.runner.status
    assert (status.state, status.why, status.step_id) == ("holding", NO_REACTIVITY, "a1.carry")
    loop.run_for(GONE_S)
    assert loop.last_change_ns(lost_ns, loop.now_ns) <= lost_ns, "nothing moves while it is gone"
    assert loop.runner.status.state == "holding"

    loop.peer("reactivity", True)
    assert loop.runner.status.state == "running"
    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 30.0)
    loop.run_for(0.5)
    assert loop.ended(plan.plan_id).event == "finished"
    outcome = loop.outcome()
    assert outcome.success, outcome.measures


def test_without_reactivity_a_plan_does_not_start_moving(plan_for, make_loop):
    loop = make_loop("coaster", mode="reactive")
    loop.peer("reactivity", False)
    loop.start(plan_for("coaster"))
    loop.run_for(0.5)
    assert loop.runner.status.state == "holding" and loop.last_change_ns(0, loop.now_ns) == 0


def test_open_loop_runs_on_without_the_reactivity_service(plan_for, make_loop):
    loop = make_loop("coaster", mode="open_loop")
    loop.peer("reactivity", False)
    loop.start(plan_for("coaster"))
    loop.run_for(0.5)
    assert loop.runner.status.state == "running" and loop.last_change_ns(0, loop.now_ns) > 0


def test_a_twin_that_went_and_came_back_before_its_first_state_does_not_hold_the_run(plan_for, make_loop):
    loop = make_loop("coaster", mode="open_loop")
    loop.peer("twin", False)
    loop.peer("twin", True)
    loop.start(plan_for("coaster"))
    loop.run_for(0.5)
    assert loop.runner.status.state == "running" and loop.last_change_ns(0, loop.now_ns) > 0
