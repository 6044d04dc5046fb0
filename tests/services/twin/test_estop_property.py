"""While the e-stop is pressed the robot does not move, whatever well-formed commands arrive (a property
over sequences of them: arm segments anywhere within the joints' limits, gripper targets, any ``rearm``,
other injections, physics between them)."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.messages import (
    GripperCommand,
    GripperTarget,
    JointTrajectory,
    JointTrajectorySegment,
    SetEStop,
    SetNoise,
    TrajectoryPoint,
)
from services.twin.sim import Sim
from tests.services.twin.scripted import H

SETTLE_S = 0.1
"""The servos take the arm's momentum out within this much of the press."""
STILL_RAD_S = 0.01
LEASE_NS = 50_000_000

_fraction = st.floats(0.0, 1.0)
_segment = st.tuples(
    st.just("segment"),
    st.sampled_from(["left", "right"]),
    st.lists(_fraction, min_size=7, max_size=7),
    st.integers(0, 2_000_000_000),
    st.integers(0, 3),
)
_gripper = st.tuples(st.just("gripper"), st.sampled_from(["left", "right"]), _fraction, st.integers(0, 3))
_other = st.tuples(st.just("noise"))
_physics = st.tuples(st.just("step"), st.integers(1, 40))
_commands = st.lists(st.one_of(_segment, _gripper, _other, _physics), min_size=1, max_size=12)


def _apply(sim: Sim, command: tuple) -> None:
    match command:
        case ("segment", side, fractions, duration_ns, rearm):
            joints = sim.robot.arms[side].joints
            lows, highs = np.array([sim.model.joint(j).range for j in joints]).T
            target = (lows + np.array(fractions) * (highs - lows)).tolist()
            trajectory = JointTrajectory(list(joints), [TrajectoryPoint(duration_ns + 1, target)])
            segment = JointTrajectorySegment(H, "jc", sim.time_ns, trajectory, rearm, LEASE_NS)
            _assert_held(sim.follow(segment))
        case ("gripper", side, opening, rearm):
            command = GripperCommand(H, "gc", sim.time_ns, GripperTarget(side, opening), rearm)
            _assert_held(sim.follow(command))
        case ("noise",):
            sim.inject(SetNoise())
        case ("step", n):
            sim.step(n)


def _assert_held(not_followed: tuple[str, str] | None) -> None:
    assert not_followed is not None and not_followed[0] == "held", f"followed or refused: {not_followed}"


def _joints(sim: Sim) -> list[str]:
    return [j for arm in sim.robot.arms.values() for j in (*arm.joints, *arm.finger_joints)]


def _joint_q(sim: Sim) -> np.ndarray:
    return np.array([sim.data.joint(j).qpos[0] for j in _joints(sim)])


def _joint_speeds(sim: Sim) -> np.ndarray:
    return np.abs([sim.data.joint(j).qvel[0] for j in _joints(sim)])


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(commands=_commands)
def test_nothing_moves_while_the_estop_is_pressed_whatever_commands_arrive(coaster_sim, commands):
    sim = coaster_sim
    sim.reset(seed=0)
    sim.inject(SetEStop(pressed=True))
    sim.step(round(SETTLE_S * 1e9 / sim.dt_ns))
    still = _joint_q(sim)
    for command in commands:
        _apply(sim, command)
        speeds = _joint_speeds(sim)
        assert speeds.max() < STILL_RAD_S, f"a joint moved at {speeds.max():.4f} rad/s after {command}"
    sim.step(40)
    assert np.abs(_joint_q(sim) - still).max() < 1e-3
