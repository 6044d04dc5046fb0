"""``between_steps``, the way prior work reacts: a deviation that is there when an action starts is caught
(the action's check fails, a new plan is asked for and run), one that happens while the action runs is
not: that is the gap reactive execution closes."""

from __future__ import annotations

from cli.loop import Loop
from common.messages import MoveObject, PlanRequest, SetEStop, Vec3

COASTER_SHIFT = Vec3(0.06, 0.0, 0.0)
"""The coaster moves 6 cm away from the robot: still in the right arm's reach, off the planned spot."""


def run_until_started(loop: Loop, step_id: str, timeout_s: float = 30.0) -> None:
    assert loop.run_until(lambda: any(e.step_id == step_id for e in loop.step_events("started")), timeout_s)


def test_a_coaster_moved_before_the_place_starts_is_caught_and_the_new_plan_places_on_it(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="between_steps")
    loop.start(plan)
    run_until_started(loop, "a0.lift")
    loop.run_for(0.5)
    assert loop.runner.status.step_id == "a0.lift", "the pick is still on when the coaster moves"
    loop.inject(MoveObject("coaster", delta=COASTER_SHIFT))
    assert loop.run_until(lambda: loop.of(PlanRequest), 10.0)
    (failed,) = loop.step_events("failed")
    assert failed.step_id == "a1.carry" and "coaster is 60 mm" in failed.reason, failed
    (request,) = loop.of(PlanRequest)
    assert request.goal == plan.goal
    assert loop.runner.status.state == "holding" and request.request_id in loop.runner.status.why
    new = loop.ended(plan.plan_id)
    assert new is None or new.event == "preempted"
    assert loop.run_until(lambda: loop.runner.status.state == "finished", 30.0)
    final = loop.runner.status.plan_id
    assert final == f"replan-{request.request_id}" and loop.runner.plan.request_id == request.request_id
    loop.run_for(0.5)
    outcome = loop.outcome()
    assert outcome.success, outcome.measures


def test_a_coaster_moved_while_the_place_runs_goes_unseen_and_the_bottle_misses_it(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="between_steps")
    loop.start(plan)
    run_until_started(loop, "a1.carry")
    loop.run_for(0.3)
    loop.inject(MoveObject("coaster", delta=COASTER_SHIFT))
    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 30.0)
    loop.run_for(0.5)
    assert loop.ended(plan.plan_id).event == "finished"
    assert not loop.step_events("failed") and not loop.of(PlanRequest)
    outcome = loop.outcome()
    assert not outcome.success and outcome.measures["bottle_coaster_distance_m"] > 0.045, outcome.measures


def test_an_estop_pressed_before_an_action_boundary_is_waited_out_not_replanned(plan_for, make_loop):
    """The planner plans nothing under a pressed e-stop: asking it would fail the task. The arms hold
    while it is pressed, so the step it caught finishes only after the release."""
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="between_steps")
    loop.start(plan)
    run_until_started(loop, "a0.lift")
    loop.inject(SetEStop(True))
    loop.run_for(1.5)
    assert not any(e.step_id == "a0.lift" for e in loop.step_events("finished"))
    assert loop.runner.status.state == "holding" and not loop.of(PlanRequest)
    loop.inject(SetEStop(False))
    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 30.0)
    assert loop.ended(plan.plan_id).event == "finished"
    assert not loop.step_events("failed") and not loop.of(PlanRequest)
    loop.run_for(0.5)
    assert loop.outcome().success
