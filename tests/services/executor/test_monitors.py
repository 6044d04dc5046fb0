"""Explicit monitors: the plug's pull step starts and stops the disconnect RT's monitor, and ends early
when it reports the plug free (``step.complete``), with the plug out; a plug that does not come out
runs the RT's timeout ladder while the pull runs, and in_hand leaves the seated plug alone."""

from __future__ import annotations

import pytest

from common.messages import MonitorCommand, ReactionRequest, StepEvent
from common.messages.reactivity import ReactionEvent


@pytest.mark.parametrize("release_force_n", [20.0, None, 45.0], ids=["weakest", "seed 0", "strongest"])
def test_the_pull_runs_the_disconnect_monitor_and_ends_early_when_the_plug_comes_free(
    plan_for, make_loop, release_force_n
):
    plan = plan_for("plug")
    pull = plan.actions[1].steps[0]
    assert pull.monitors == ["disconnect"] and pull.may_end_early
    loop = make_loop("plug", mode="reactive", engine=True, release_force_n=release_force_n)
    assert loop.run_plan(plan).event == "finished"

    start, stop = loop.logged(MonitorCommand)
    assert (start.msg.command, stop.msg.command) == ("start", "stop")
    assert start.msg.rt == "disconnect" and start.msg.step_id == pull.id
    assert start.msg.bindings == {**plan.actions[1].args, "hand": "right"}
    (complete,) = [m for m in loop.logged(ReactionRequest) if m.msg.policy == "step.complete"]
    assert complete.msg.step_id == pull.id
    started = next(e for e in loop.logged_steps("started") if e.msg.step_id == pull.id)
    finished = next(e for e in loop.logged_steps("finished") if e.msg.step_id == pull.id)
    assert finished.msg.reason == "ended early: step.complete"
    assert finished.t_ns == complete.t_ns == stop.t_ns, "the step ends in the period the reaction came"
    assert finished.t_ns - started.t_ns < pull.duration_ns * 0.6, "well before the planned end of the pull"

    held = loop.commanded()[1][loop.commanded()[0] > finished.t_ns]
    assert abs(held - held[0]).max() == 0, "the arm holds where it was commanded when the pull ended"
    outcome = loop.outcome()
    assert outcome.success and outcome.measures["plug_disconnected"] == 1, outcome.measures
    assert outcome.measures["plug_travel_m"] < 0.05, "it stopped pulling soon after the plug came out"


def test_a_stuck_plug_times_the_disconnect_monitor_out_during_the_pull_though_the_fingers_slip(
    plan_for, make_loop
):
    plan = plan_for("plug")
    pull = plan.actions[1].steps[0]
    loop = make_loop("plug", mode="reactive", engine=True, release_force_n=200.0)
    loop.start(plan)
    assert loop.run_until(lambda: bool(loop.of(ReactionRequest)), 10.0)
    started = next(e for e in loop.logged(StepEvent) if e.msg.step_id == pull.id and e.msg.event == "started")
    (request,) = loop.logged(ReactionRequest)
    assert (request.msg.policy, request.msg.step_id) == ("symb.replan", pull.id)
    (timed_out,) = [e for e in loop.of(ReactionEvent) if e.kind == "timed_out"]
    assert "disconnect" in timed_out.monitors[0] and "timed out after 1.500 s" in timed_out.detail
    assert request.t_ns - started.t_ns < pull.duration_ns, "while the pull runs: the plan is there for it"
    assert not [e for e in loop.of(ReactionEvent) if e.kind == "triggered"], "neither the slip nor in_hand"
    slipped = loop.observed.facts
    assert "connected(plug, socket)" in map(str, slipped) and "bound(plug, right)" not in map(str, slipped)
