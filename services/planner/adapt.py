"""geom.adapt: the remaining end-effector path moved by the observed offset, re-solved by IK, no search."""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise

import msgspec
import numpy as np

from common.messages import Action, JointTrajectory, Pose, Step, Trigger
from common.robot.transforms import pose_from_arrays, pose_to_arrays
from services.planner.errors import (
    GeometryError,
    IkFailedError,
    NotApplicableError,
    PathInCollisionError,
    TimingError,
)
from services.planner.motion import MAX_IK_JUMP_RAD
from services.planner.templates import Grounding
from services.planner.timing import check_trajectory, time_parameterise

__all__ = ["adapted"]

ADAPT_STEP_RAD = 0.05
"""The planned path is resampled this finely (largest joint change) before it is shifted."""


def adapted(
    grounding: Grounding, actions: Sequence[Action], first: int, triggers: Sequence[Trigger]
) -> list[Action]:
    """``actions`` (the current one from step ``first`` on) with the path shifted, or NotApplicableError."""
    action = actions[0]
    arm = action.steps[first].arm
    delta = _hand_shift(triggers, grounding, arm)
    shifted = _Shifter(grounding, arm, delta)
    steps = []
    for step in action.steps[first:]:
        try:
            steps.append(shifted.step(step))
        except GeometryError as error:
            raise NotApplicableError(f"geom.adapt: step {step.id} shifted by {_mm(delta)}: {error}") from None
    return [msgspec.structs.replace(action, steps=steps), *actions[1:]]


class _Shifter:
    """Re-solves one arm's planned steps along its end-effector path moved by ``delta`` (world, m)."""

    def __init__(self, grounding: Grounding, arm: str, delta: np.ndarray) -> None:
        self.g, self.arm, self.delta = grounding, arm, delta
        self.motion = grounding.motions[arm]
        self.kin = grounding.scene.kin

    def step(self, step: Step) -> Step:
        """``step`` with its trajectory (when it is this arm's) shifted, and what it expects moved with it.

        What the step grasps or releases changes the scene for the steps after it, as in the plan.
        """
        if step.arm != self.arm:
            return step
        notes = {"commanded_ee": {**step.commanded_ee, self.arm: self._moved(step.commanded_ee[self.arm])}}
        if step.trajectory is not None:
            trajectory = self._retimed(self._solved(step))
            notes |= {"trajectory": trajectory, "duration_ns": trajectory.points[-1].t_ns}
        notes["expected_in_hand"] = self._in_hand(step)
        for name, arm in step.binds.items():
            self.g.hold(name, arm)
        for name in step.releases:
            self.g.let_go(name, self.g.pose_of(name))
        return msgspec.structs.replace(step, **notes)

    def _solved(self, step: Step) -> np.ndarray:
        """IK of every shifted sample in turn, seeded with the one before; starts at the present joints."""
        path = [self.motion.arm_q(self.g.q)]
        for k, q in enumerate(_resampled(step.trajectory.points), 1):
            pose = self._moved(self.kin.fk(self.arm, q))
            result = self.kin.solve_ik(self.arm, pose, path[-1], restarts=0)
            jump = float(np.abs(np.asarray(result.q) - path[-1]).max())
            if not result.success or jump > MAX_IK_JUMP_RAD:
                why = f"a jump of {jump:.2f} rad" if result.success else "no solution"
                raise IkFailedError(f"{self.arm} arm: IK along the shifted path at sample {k}: {why}", k)
            path.append(np.asarray(result.q))
        return np.array(path)

    def _retimed(self, path: np.ndarray) -> JointTrajectory:
        """The path timed and checked densely along the curve the twin follows; the arm ends there."""
        trajectory = time_parameterise(self.motion.joint_names, path, self.g.limits)
        check = check_trajectory(trajectory, self.g.limits, self.g.scene, self.g.q)
        if check.collision is not None:
            raise PathInCollisionError(
                f"{self.arm} arm: the shifted path collides: {check.collision}", [check.collision], -1
            )
        if not check.ok:
            raise TimingError(
                f"{self.arm} arm: the shifted path exceeds its limits (velocity x{check.velocity_ratio:.2f}, "
                f"acceleration x{check.acceleration_ratio:.2f})"
            )
        self.g.q = self.motion.full(self.g.q, path[-1])
        return trajectory

    def _in_hand(self, step: Step) -> dict[str, Pose]:
        """Held objects where the observation puts them in the hand (the offset stays; the hand moved)."""
        return {
            name: self.g.in_hand[name][1] if name in self.g.in_hand else transform
            for name, transform in step.expected_in_hand.items()
        }

    def _moved(self, pose: Pose) -> Pose:
        position, quat = pose_to_arrays(pose)
        return pose_from_arrays(position + self.delta, quat)


def _hand_shift(triggers: Sequence[Trigger], grounding: Grounding, arm: str) -> np.ndarray:
    """How far the hand moves (world, m): against an offset of what it holds, with one of a free object."""
    offsets = {name: pose for trigger in triggers for name, pose in trigger.offsets.items()}
    if not offsets:
        raise NotApplicableError(
            "geom.adapt needs an object offset, and no trigger of the request states one"
        )
    name, offset = next(iter(offsets.items()))
    d = pose_to_arrays(offset)[0]
    held = grounding.in_hand.get(name, ("", None))[0]
    return -d if held == arm else d


def _resampled(points: Sequence) -> list[np.ndarray]:
    """The planned trajectory's waypoints after the first, with points between them every ADAPT_STEP_RAD."""
    positions = np.array([p.positions for p in points])
    samples = []
    for a, b in pairwise(positions):
        count = max(1, int(np.ceil(np.abs(b - a).max() / ADAPT_STEP_RAD)))
        samples += [a + s * (b - a) for s in np.linspace(0.0, 1.0, count + 1)[1:]]
    return samples


def _mm(delta: np.ndarray) -> str:
    return "(" + ", ".join(f"{v * 1000:.0f}" for v in delta) + ") mm"
