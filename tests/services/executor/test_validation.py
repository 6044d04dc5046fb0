"""Bad plans are refused before anything runs: the reason names the action, the step and the field, and
the robot does not move. Each case spoils one thing of the coaster scene's real plan."""

from __future__ import annotations

from collections.abc import Callable

import msgspec
import pytest

from common.messages import (
    GripperCommand,
    GripperTarget,
    JointTrajectorySegment,
    Plan,
    PlanEvent,
    Pose,
    Step,
    TrajectoryPoint,
    Vec3,
)


def with_step(plan: Plan, action: int, step: int, change: Callable[[Step], Step]) -> Plan:
    actions = list(plan.actions)
    steps = list(actions[action].steps)
    steps[step] = change(steps[step])
    actions[action] = msgspec.structs.replace(actions[action], steps=steps)
    return msgspec.structs.replace(plan, actions=actions)


def joints_renamed(step: Step, first: str) -> Step:
    trajectory = step.trajectory
    names = [first, *trajectory.joint_names[1:]]
    return msgspec.structs.replace(step, trajectory=msgspec.structs.replace(trajectory, joint_names=names))


def point_changed(step: Step, index: int, point: Callable[[TrajectoryPoint], TrajectoryPoint]) -> Step:
    """``step`` with one trajectory point replaced in place, past the trajectory's own checks (as an
    in-process caller could: the points are a list)."""
    trajectory = msgspec.structs.replace(step.trajectory, points=list(step.trajectory.points))
    trajectory.points[index] = point(trajectory.points[index])
    return msgspec.structs.replace(step, trajectory=trajectory)


NAN = float("nan")
CASES: dict[str, tuple[Callable[[Plan], Plan], str]] = {
    "unknown joint": (
        lambda p: with_step(p, 0, 0, lambda s: joints_renamed(s, "openarm_right_joint9")),
        "action 'a0' step 'a0.approach': trajectory.joint_names: unknown joint 'openarm_right_joint9' "
        "for arm 'right'",
    ),
    "the other arm's joint": (
        lambda p: with_step(p, 0, 1, lambda s: joints_renamed(s, "openarm_left_joint1")),
        "step 'a0.reach': trajectory.joint_names: unknown joint 'openarm_left_joint1' for arm 'right'",
    ),
    "unknown arm": (
        lambda p: with_step(p, 0, 0, lambda s: msgspec.structs.replace(s, arm="middle")),
        "step 'a0.approach': arm: unknown arm 'middle'; arms: left, right",
    ),
    "unknown gripper": (
        lambda p: with_step(
            p, 0, 2, lambda s: msgspec.structs.replace(s, gripper=GripperTarget("middle", 0.0))
        ),
        "step 'a0.close': gripper.gripper: unknown gripper 'middle'; grippers: left, right",
    ),
    "unknown object": (
        lambda p: with_step(p, 1, 0, lambda s: msgspec.structs.replace(s, expected_objects={"vase": Pose()})),
        "step 'a1.carry': expected_objects: unknown object 'vase'; the world has: bottle, coaster, table",
    ),
    "a step id twice": (
        lambda p: with_step(p, 1, 0, lambda s: msgspec.structs.replace(s, id="a0.reach")),
        "step id 'a0.reach' is used twice",
    ),
    "a step that does nothing": (
        lambda p: with_step(
            p, 1, 2, lambda s: msgspec.structs.replace(s, gripper=None, trajectory=None, duration_ns=0)
        ),
        "step 'a1.open': does nothing",
    ),
    "non-monotonic times": (
        lambda p: with_step(
            p, 0, 1, lambda s: point_changed(s, 3, lambda q: msgspec.structs.replace(q, t_ns=1))
        ),
        "step 'a0.reach': trajectory.points[3].t_ns: 1 is not after the previous point's",
    ),
    "a non-finite position": (
        lambda p: with_step(
            p, 1, 1, lambda s: point_changed(s, 2, lambda q: msgspec.structs.replace(q, positions=[NAN] * 7))
        ),
        "step 'a1.lower': trajectory.points[2].positions: openarm_right_joint1 is nan, not a finite number",
    ),
    "a non-finite velocity": (
        lambda p: with_step(
            p, 1, 1, lambda s: point_changed(s, 2, lambda q: msgspec.structs.replace(q, velocities=[NAN] * 7))
        ),
        "trajectory.points[2].velocities: openarm_right_joint1 is nan",
    ),
    "a non-finite expected pose": (
        lambda p: with_step(
            p, 1, 0, lambda s: msgspec.structs.replace(s, expected_objects={"coaster": Pose(Vec3(NAN))})
        ),
        "step 'a1.carry': expected_objects['coaster'] has a non-finite value",
    ),
    "a joint past its limit": (
        lambda p: with_step(
            p, 0, 1, lambda s: point_changed(s, 2, lambda q: msgspec.structs.replace(q, positions=[9.0] * 7))
        ),
        "trajectory.points[2].positions: openarm_right_joint1 9.0000 rad is outside [-1.3963, 3.4907]",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_plan_is_refused_naming_what_is_wrong_and_nothing_moves(case, plan_for, make_loop):
    spoil, reason = CASES[case]
    bad = spoil(plan_for("coaster"))
    loop = make_loop("coaster", mode="reactive")
    loop.start(bad)
    loop.run_for(0.3)
    (event,) = loop.of(PlanEvent)
    assert event.event == "refused" and event.plan_id == bad.plan_id, event
    assert reason in event.reason, event.reason
    assert event.reason.startswith("plan 'plan-coaster' revision 0: ")
    assert not loop.of(JointTrajectorySegment) and not loop.of(GripperCommand)
    assert loop.last_change_ns(0, loop.now_ns) == 0, "the arms did not move"
    assert loop.runner.status.state == "idle"


def test_a_bad_plan_does_not_disturb_the_plan_that_runs(plan_for, make_loop):
    plan = plan_for("coaster")
    loop = make_loop("coaster", mode="reactive")
    loop.start(plan)
    loop.run_for(0.5)
    spoil, _ = CASES["unknown joint"]
    loop.send(msgspec.structs.replace(spoil(plan), plan_id="bad"))
    loop.run_for(0.2)
    assert [e.event for e in loop.of(PlanEvent)] == ["accepted", "refused"]
    assert loop.runner.status.plan_id == plan.plan_id and loop.runner.status.state == "running"
