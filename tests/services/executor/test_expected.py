"""The expected state: one per observed state, after that period's commands, stamped with it; what the
running step assumes; and the end-effector poses of exactly what the twin is commanded at that instant."""

from __future__ import annotations

import numpy as np

from common.messages import ExpectedState, InHand, JointTrajectorySegment, ObservedState
from common.robot.transforms import pose_to_arrays
from tests.services.executor.test_between_steps import run_until_started


def test_every_observed_state_gets_one_expected_state_after_its_commands(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive")
    replies: list[list] = []
    handle = loop.runner.handle

    def spied(msg):
        out = handle(msg)
        if isinstance(msg, ObservedState):
            replies.append(out)
        return out

    loop.runner.handle = spied
    loop.run_for(0.05)
    loop.start(plan)
    loop.run_for(0.5)
    for out in replies:
        assert isinstance(out[-1], ExpectedState) and sum(isinstance(m, ExpectedState) for m in out) == 1
    assert any(isinstance(m, JointTrajectorySegment) for out in replies for m in out[:-1])
    expected = loop.of(ExpectedState)
    assert [e.header.stamp_ns for e in expected] == [t for t, _ in loop.joint_speeds]
    idle, running = expected[0], expected[-1]
    assert (idle.plan_id, idle.step_id, idle.objects, idle.mode) == ("", "", {}, "reactive")
    assert (running.plan_id, running.action_id, running.step_id) == (plan.plan_id, "a0", "a0.approach")


def test_it_carries_what_the_step_assumes_with_held_objects_in_the_hand_that_bound_them(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive")
    loop.start(plan)
    run_until_started(loop, "a0.lift")
    lift = plan.actions[0].steps[3]
    expected = loop.of(ExpectedState)[-1]
    assert (expected.step_id, expected.step_kind, expected.action_name) == ("a0.lift", "lift", "pick")
    assert expected.action_args == plan.actions[0].args
    assert expected.in_hand == {"bottle": InHand("right", lift.expected_in_hand["bottle"])}
    assert expected.objects == lift.expected_objects and expected.facts == lift.expected_facts
    assert not expected.holding


def test_the_commanded_end_effectors_are_those_of_the_joints_the_twin_follows_at_that_instant(
    plan_for, make_loop, kinematics
):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive")
    loop.start(plan)
    run_until_started(loop, "a1.carry")
    loop.run_for(0.3)
    times, ctrl = np.array(loop.ctrl_times), np.array(loop.ctrl)
    arms = kinematics.description.arms
    checked = 0
    for expected in loop.of(ExpectedState)[5::10]:
        q = ctrl[np.flatnonzero(times == expected.header.stamp_ns)[0]]
        start = 0
        for side, arm in arms.items():
            fk = kinematics.fk(side, q[start : start + len(arm.joints)])
            start += len(arm.joints)
            np.testing.assert_allclose(
                pose_to_arrays(expected.commanded_ee[side])[0], pose_to_arrays(fk)[0], atol=1e-9
            )
        checked += 1
    assert checked > 30
