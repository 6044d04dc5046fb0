"""The Runner's protocol in the closed loop: which reactions it acts on in which mode, pending reactions and
their timeout, a latched halt, a refused command, a lost twin, and one plan preempting another."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from cli.loop import Loop
from common.messages import (
    CommandResult,
    JointTrajectorySegment,
    OperatorAnswer,
    OperatorRequest,
    PlanEvent,
    PlanRequest,
    PlanUpdateResult,
    ReactionRequest,
    SetEStop,
)
from common.messages.reactivity import ReactionEvent
from tests.services.executor.test_between_steps import run_until_started
from tests.services.executor.test_updates import MAX_STEP_RAD, per_period_changes, replanned_carry


def reaction(loop: Loop, policy: str, request_id: str, **fields) -> ReactionRequest:
    status = loop.runner.status
    given = {"plan_id": status.plan_id, "revision": status.revision, "action_id": status.action_id,
             "step_id": status.step_id} | fields  # fmt: skip
    return ReactionRequest(loop.header(), request_id, policy, **given)


def moving(loop: Loop, since_ns: int) -> bool:
    return loop.last_change_ns(since_ns, loop.now_ns) > since_ns


def test_open_loop_and_between_steps_do_not_act_on_reactions(plan_for, make_loop):
    for mode in ("open_loop", "between_steps"):
        loop = make_loop("coaster", mode=mode)
        loop.start(plan_for("coaster"))
        loop.run_for(0.5)
        for policy in ("exec.halt", "geom.replan", "teleop.error"):
            loop.send(reaction(loop, policy, f"rx-{policy}"))
        sent_ns = loop.now_ns
        loop.run_for(0.3)
        assert loop.runner.status.state == "running" and moving(loop, sent_ns), mode
        assert not loop.of(OperatorRequest)


def test_open_loop_and_between_steps_refuse_plan_updates(plan_for, make_loop):
    for mode in ("open_loop", "between_steps"):
        plan = plan_for("coaster")
        loop = make_loop("coaster", mode=mode)
        loop.start(plan)
        run_until_started(loop, "a1.carry")
        loop.send(replanned_carry(plan, loop.observed, f"up-{mode}"))
        loop.tick()
        (result,) = loop.of(PlanUpdateResult)
        assert result.status == "refused" and f"in {mode} mode plans run as they were made" in result.reason
        assert loop.runner.plan.revision == 0


def test_an_episode_restart_aborts_the_plan_and_commands_from_where_the_arms_now_are(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="open_loop")
    loop.start(plan)
    run_until_started(loop, "a1.carry")
    loop.sim.reset(seed=0)
    loop.tick()
    (aborted,) = [e for e in loop.of(PlanEvent) if e.event == "aborted"]
    assert "episode restarted" in aborted.reason and loop.runner.status.state == "aborted"
    segments = loop.of(JointTrajectorySegment)
    assert segments[-1].start_ns == 0, "a hold from the new episode's start"
    restart = loop.sim.observe(loop.header())
    names, positions = restart.joints.names, restart.joints.positions
    held = dict(
        zip(segments[-1].trajectory.joint_names, segments[-1].trajectory.points[0].positions, strict=True)
    )
    assert all(abs(held[n] - p) < 1e-6 for n, p in zip(names, positions, strict=True) if n in held)


def test_a_reaction_about_another_revision_is_ignored(plan_for, make_loop):
    loop = make_loop("coaster", mode="reactive")
    loop.start(plan_for("coaster"))
    loop.run_for(0.5)
    loop.send(reaction(loop, "geom.replan", "rx-old", revision=3))
    sent_ns = loop.now_ns
    loop.run_for(0.3)
    assert loop.runner.status.state == "running" and moving(loop, sent_ns)


def test_a_pending_replan_holds_the_arms_and_without_an_update_an_operator_is_asked(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive", pending_timeout_s=0.5)
    loop.start(plan)
    run_until_started(loop, "a1.carry")
    loop.send(reaction(loop, "geom.adapt", "rx-adapt"))
    loop.tick()
    assert loop.runner.status.state == "running", "geom.adapt keeps going"
    loop.send(reaction(loop, "geom.replan", "rx-replan", supersedes="rx-adapt"))
    loop.tick()
    held_ns = loop.now_ns
    status = loop.runner.status
    assert status.state == "holding" and "rx-replan" in status.why
    late = replanned_carry(plan, loop.observed, "rx-adapt")
    loop.send(late)
    loop.run_for(0.6)
    (superseded,) = [r for r in loop.of(PlanUpdateResult) if r.request_id == "rx-adapt"]
    assert superseded.status == "refused" and "superseded by rx-replan" in superseded.reason
    (asked,) = loop.of(OperatorRequest)
    assert "no plan update for geom.replan (rx-replan) within 0.5 s" in asked.what_failed
    assert asked.tried == ["geom.adapt", "geom.replan"] and asked.step_id == "a1.carry"
    assert loop.runner.status.state == "paused" and not moving(loop, held_ns)

    loop.send(msgspec.structs.replace(late, request_id="rx-replan"))
    loop.tick()
    (too_late,) = [r for r in loop.of(PlanUpdateResult) if r.request_id == "rx-replan"]
    assert too_late.status == "refused" and "after the pending timeout" in too_late.reason
    loop.send(OperatorAnswer(loop.header(), asked.request_id, "resume"))
    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 30.0)
    assert loop.ended(plan.plan_id).event == "finished"
    assert per_period_changes(loop).max() <= MAX_STEP_RAD + 1e-9


def test_a_halt_stays_latched_until_it_resolves_and_then_a_replan_is_asked_when_configured(
    plan_for, make_loop
):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive", after_halt="replan")
    loop.start(plan)
    run_until_started(loop, "a0.reach")
    loop.send(reaction(loop, "exec.halt", "rx-halt"))
    loop.tick()
    halted_ns = loop.now_ns
    loop.send(ReactionEvent(loop.header(), "resolved", "rx-other"))
    loop.run_for(0.3)
    assert loop.runner.status.state == "halted" and not moving(loop, halted_ns)
    loop.send(ReactionEvent(loop.header(), "resolved", "rx-halt", policy="exec.halt"))
    loop.tick()
    (asked,) = loop.of(PlanRequest)
    assert asked.goal == plan.goal and loop.runner.status.state == "holding"
    assert loop.run_until(lambda: loop.runner.status.state == "finished", 40.0)
    assert loop.runner.plan.request_id == asked.request_id
    assert loop.ended(plan.plan_id).event == "preempted"
    assert loop.outcome().success


def test_a_command_the_twin_refuses_fails_the_step_and_the_plan(plan_for, make_loop, monkeypatch):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="open_loop")
    joint = "openarm_right_joint1"
    home = loop.sim.robot.home_q[joint]
    monkeypatch.setitem(loop.sim._limits, joint, (home - 1e-3, home + 1e-3))  # a twin whose arm moves less
    loop.start(plan)
    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 5.0)
    failed = loop.ended(plan.plan_id)
    assert failed.event == "failed" and "the twin refused" in failed.reason and joint in failed.reason
    (step,) = loop.step_events("failed")
    assert step.step_id.startswith("a0.") and step.reason == failed.reason
    assert loop.runner.status.state == "failed"


@pytest.mark.parametrize("mode", ["open_loop", "reactive"])
def test_in_every_mode_the_estop_holds_the_plan_and_the_first_command_after_the_release_re_arms(
    plan_for, make_loop, mode
):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode=mode, engine=mode == "reactive")
    loop.start(plan)
    run_until_started(loop, "a0.reach")
    loop.run_for(0.5)
    loop.inject(SetEStop(True))
    loop.run_for(1.0)
    assert loop.runner.status.state in ("holding", "halted") and loop.ended(plan.plan_id) is None
    assert not [r for r in loop.of(CommandResult) if r.status == "refused"]
    loop.inject(SetEStop(False))
    released_ns = loop.now_ns
    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 40.0)
    assert loop.ended(plan.plan_id).event == "finished"
    (first, *_) = loop.of(JointTrajectorySegment, released_ns)
    assert first.rearm == 1, "the first command after the release names it"
    assert loop.outcome().success


def test_a_halt_resolved_while_the_estop_is_still_pressed_stays_until_it_is_released(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive")
    loop.start(plan)
    run_until_started(loop, "a0.reach")
    loop.send(reaction(loop, "exec.halt", "rx-halt"))
    loop.inject(SetEStop(True))
    loop.run_for(0.3)
    loop.send(ReactionEvent(loop.header(), "resolved", "rx-halt", policy="exec.halt"))
    loop.run_for(0.5)
    assert loop.runner.status.state == "halted", "the halt stays while the e-stop is pressed"
    loop.inject(SetEStop(False))
    loop.run_for(0.3)
    assert loop.runner.status.state == "running", "released, the resolved halt goes and the step carries on"


def test_nothing_is_commanded_while_the_twin_is_gone_and_the_run_carries_on_when_it_is_back(
    plan_for, make_loop
):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive")
    loop.start(plan)
    run_until_started(loop, "a0.reach")
    loop.run_for(0.3)
    loop.peer("twin", False)
    gone_ns = loop.now_ns
    loop.run_for(2.0)
    assert not loop.of(JointTrajectorySegment, since_ns=gone_ns)
    assert loop.runner.status.state == "holding" and "twin" in loop.runner.status.why
    loop.peer("twin", True)
    back_ns = loop.now_ns
    loop.tick()
    (hold, *_) = loop.of(JointTrajectorySegment, since_ns=back_ns)
    assert len(hold.trajectory.points) == 1, "the first thing sent on its return is a hold"
    assert loop.run_until(lambda: loop.ended(plan.plan_id) is not None, 30.0)
    assert loop.ended(plan.plan_id).event == "finished"


def test_a_new_plan_preempts_the_running_one_and_joins_from_where_the_arms_are(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive")
    loop.start(plan)
    run_until_started(loop, "a1.carry")
    loop.run_for(0.4)
    other = msgspec.structs.replace(plan, plan_id="plan-again")
    loop.send(other)
    loop.tick()
    events = [(e.plan_id, e.event) for e in loop.of(PlanEvent)]
    assert events[-2:] == [("plan-again", "accepted"), (plan.plan_id, "preempted")]
    assert loop.step_events()[-1].event == "preempted" and loop.step_events()[-1].step_id == "a1.carry"
    loop.tick()
    assert loop.runner.status.plan_id == "plan-again" and loop.runner.status.step_id == "a0.approach"
    loop.run_for(3.0)
    changes = per_period_changes(loop)
    assert changes.max() <= MAX_STEP_RAD + 1e-9, changes.max()
    assert np.count_nonzero(changes) > 100


def test_a_twin_not_yet_alive_gets_no_command_until_it_is(plan_for, make_loop):
    loop = make_loop("coaster", mode="reactive")
    loop.peer("twin", False)
    loop.start(plan_for("coaster"))
    loop.run_for(0.3)
    assert not loop.of(JointTrajectorySegment) and loop.runner.status.state == "holding"
    loop.peer("twin", True)
    back_ns = loop.now_ns
    loop.run_for(0.3)
    assert loop.runner.status.state == "running" and moving(loop, back_ns)
