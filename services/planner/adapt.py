"""geom.adapt: the rest of the plan's end-effector path moved to fit what the triggers saw, by IK, no search.

The deviations a request states become one *correction* of the hand's poses,
``hand' = left · hand · right`` (world poses):

- an object that slipped in the moving hand gives ``right = X_planned · X_observed⁻¹``
  (hand frame), so the object follows its planned path while the hand holds it,
  and the hand goes on moving relative to that path until the action that
  releases it ends;
- a free object that is not where the plan expects it (a coaster moved) gives
  ``left = T_observed · T_expected⁻¹`` (world frame), applied to the steps of
  actions that take that object as an argument: the hand follows the object
  until it takes it up (a bottle pushed on the approach is grasped where it is,
  and from there on it sits in the hand as planned: the place is not moved).

Each step of the arm is resampled (every :data:`ADAPT_STEP_RAD` of the largest
joint change), every sample's grasp-site pose corrected and solved by IK seeded
with the sample before (carrying its joint offset, so one or two iterations
suffice), re-timed and re-checked densely along the curve the twin follows.
Where the correction changes between steps (the first adapted step, a support
object appearing among an action's arguments), the step blends from the old
correction to the new one over its length, so the command never jumps. Once
no correction is left (the object was put down and the next motion is a
transit home) that step blends back onto the old joint path in joint space and
the plan after it is kept as it was. Contacts a template allows on purpose (open
jaws around an object before a grasp) are not allowed again, so a corrected
reach into a grasp is not applicable: that is geom.replan's.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property

import msgspec
import numpy as np

from common.messages import Action, JointTrajectory, Pose, Step, Trigger
from common.robot.transforms import (
    compose,
    inverse,
    matrix_to_pose,
    pose_from_arrays,
    pose_to_arrays,
    pose_to_matrix,
    quat_angle,
    quat_conjugate,
    quat_mul,
    quat_normalise,
    quat_to_matrix,
    slerp,
)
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

__all__ = ["ADAPT_STEP_RAD", "Correction", "adapted"]

ADAPT_STEP_RAD = 0.12
"""The planned path is resampled this finely (largest joint change) before it is corrected."""
CHECK_STEP_RAD = 0.04
"""The corrected curve is checked for collisions this finely: twice the planner's 0.01 rad, as it stays
within centimetres of a path that was checked at that resolution."""
IDENTITY = Pose()


@dataclass(frozen=True)
class Correction:
    """``hand' = left · hand · right``: a world-frame move of the hand, and a move in its own frame."""

    left: Pose = IDENTITY
    right: Pose = IDENTITY

    def apply(self, hand: Pose) -> Pose:
        return matrix_to_pose(self.transform(pose_to_matrix(hand)))

    def transform(self, hand: np.ndarray) -> np.ndarray:
        """:meth:`apply` on a 4x4 transform (the resampled path's IK targets stay matrices)."""
        return self._left @ hand @ self._right

    @cached_property
    def _left(self) -> np.ndarray:
        return pose_to_matrix(self.left)

    @cached_property
    def _right(self) -> np.ndarray:
        return pose_to_matrix(self.right)

    def towards(self, other: Correction, s: float, hand: np.ndarray) -> np.ndarray:
        """``hand`` (4x4) under the correction ``s`` of the way (0..1) from this one to ``other``."""
        return _between(self.left, other.left, s) @ hand @ _between(self.right, other.right, s)

    @cached_property
    def is_identity(self) -> bool:
        return _is_identity(self.left) and _is_identity(self.right)


def adapted(
    grounding: Grounding, actions: Sequence[Action], first: int, triggers: Sequence[Trigger]
) -> list[Action]:
    """``actions`` (the current one from step ``first`` on) with the hand's path corrected.

    Raises :class:`NotApplicableError` saying which step could not be corrected and why.
    """
    arm = actions[0].steps[first].arm
    deviations = _Deviations.of(triggers, grounding, arm, actions[0].steps[first])
    walk = _Walk(grounding, arm, deviations)
    out: list[Action] = []
    for i, action in enumerate(actions):
        out.append(
            msgspec.structs.replace(action, steps=walk.action(action, action.steps[first if i == 0 else 0 :]))
        )
        if walk.rejoined:
            return [*out, *actions[i + 1 :]]
    return out


@dataclass(frozen=True)
class _Deviations:
    """What the triggers saw, as corrections: the held object's (``right``), and each free object's."""

    held: str
    right: Pose
    free: Mapping[str, Pose]
    observed: Mapping[str, Pose]

    @classmethod
    def of(cls, triggers: Sequence[Trigger], g: Grounding, arm: str, step: Step) -> _Deviations:
        names = sorted({n for t in triggers for n in (*t.offsets, *t.observed) if n in g.objects})
        held, right, free, observed = "", IDENTITY, {}, {}
        for name in names:
            if g.in_hand.get(name, ("",))[0] == arm:
                planned = step.expected_in_hand.get(name) or _planned_in_hand(triggers, g, arm, name)
                held, right = name, compose(planned, inverse(g.in_hand[name][1]))
            elif name in g.poses:
                observed[name] = g.poses[name]
                free[name] = compose(g.poses[name], inverse(_expected(triggers, name, g.poses[name])))
        if not held and not free:
            raise NotApplicableError(
                f"geom.adapt needs the offset of an object in the {arm} hand or of a free object, and no "
                f"trigger of the request states one (objects named: {', '.join(names) or 'none'})"
            )
        return cls(held, right, free, observed)

    def left_for(self, action: Action, held: Collection[str]) -> Pose:
        """The world-frame correction of ``action``: its free argument's, if one deviated. An object
        in ``held`` was taken up since it was seen: it is where the hand holds it, no longer followed."""
        moved = [self.free[n] for n in action.args.values() if n in self.free and n not in held]
        if len(moved) > 1 and not _close(moved[0], moved[1]):
            raise NotApplicableError(
                f"geom.adapt: {action.id} takes two objects that moved differently; that needs a replan"
            )
        return moved[0] if moved else IDENTITY


class _Walk:
    """Corrects one arm's steps in plan order, keeping the grounding's state (joints, holds) in step."""

    def __init__(self, grounding: Grounding, arm: str, deviations: _Deviations) -> None:
        self.g, self.arm, self.dev = grounding, arm, deviations
        self.motion = grounding.motions[arm]
        self.kin = grounding.scene.kin
        self.now = Correction()
        self.rejoined = False
        self.started = False
        self.placed: dict[str, Pose] = {}
        """Objects this hand put down while corrected, and the left correction they were put down with."""

    def action(self, action: Action, steps: Sequence[Step]) -> list[Step]:
        left = self.dev.left_for(action, self.g.in_hand)
        released = False
        out = []
        for k, step in enumerate(steps):
            if self.rejoined:
                return [*out, *steps[k:]]
            holding = self.dev.held in self.g.in_hand and self.g.in_hand[self.dev.held][0] == self.arm
            right = self.dev.right if holding or (released and self.dev.held) else IDENTITY
            try:
                out.append(self._step(step, Correction(left, right)))
            except GeometryError as error:
                raise NotApplicableError(f"geom.adapt: step {step.id} corrected: {error}") from None
            released |= self.dev.held in step.releases
        self.g.finish(action.effects)
        return out

    def _step(self, step: Step, target: Correction) -> Step:
        if step.arm != self.arm:
            return self._other_arm(step)
        notes: dict = {}
        if step.trajectory is not None:
            if target.is_identity and self.started and not self.now.is_identity:
                path, self.rejoined = self._rejoined(step.trajectory), True
                planned_ns = step.trajectory.points[-1].t_ns
            else:
                path, planned_ns = self._solved(step.trajectory, target)
            trajectory = self._retimed(path, planned_ns)
            notes |= {"trajectory": trajectory, "duration_ns": trajectory.points[-1].t_ns}
            self.now, self.started = target, True
        end = self.now if not self.rejoined else Correction()
        notes["commanded_ee"] = {**step.commanded_ee, self.arm: end.apply(step.commanded_ee[self.arm])}
        notes["expected_in_hand"] = {
            name: self.g.in_hand[name][1] if name == self.dev.held and name in self.g.in_hand else pose
            for name, pose in step.expected_in_hand.items()
        }
        for name, arm in step.binds.items():
            self.g.take_up(name, arm)
        for name in step.releases:
            self.g.let_go(name, self.g.pose_of(name))
            self.placed[name] = self.now.left
        notes["expected_objects"] = {
            name: self._expected(name, pose) for name, pose in step.expected_objects.items()
        }
        return msgspec.structs.replace(step, **notes)

    def _expected(self, name: str, planned: Pose) -> Pose:
        """Where ``name`` now stands for the plan: one this hand put down while following a moved object
        moved with it, a moved object it did not put down where it was seen."""
        if name in self.placed:
            return compose(self.placed[name], planned)
        return self.dev.observed.get(name, planned)

    def _other_arm(self, step: Step) -> Step:
        """The other arm's step as planned, checked against this arm where the correction put it."""
        if step.trajectory is None:
            return step
        motion = self.g.motions[step.arm]
        if not self.now.is_identity:
            check = check_trajectory(step.trajectory, self.g.limits, self.g.scene, self.g.q)
            if check.collision is not None:
                raise PathInCollisionError(
                    f"{step.arm} arm's planned {step.kind} collides with the corrected {self.arm} arm: "
                    f"{check.collision}",
                    [check.collision],
                    -1,
                )
        self.g.q = motion.full(self.g.q, step.trajectory.points[-1].positions)
        return step

    def _solved(self, trajectory: JointTrajectory, target: Correction) -> tuple[np.ndarray, int]:
        """IK of every corrected sample in turn, from the present joints, blending ``now`` into ``target``;
        and the planned time of the samples solved (the corrected path takes no less)."""
        previous, samples, planned_ns = self._ahead(trajectory)
        same = (self.now.left, self.now.right) == (target.left, target.right)
        path = [self.motion.arm_q(self.g.q)]
        carried = path[0] - previous
        for k, q in enumerate(samples, 1):
            hand = self.kin.fk_matrix(self.arm, q)
            hand = target.transform(hand) if same else self.now.towards(target, k / len(samples), hand)
            result = self.kin.solve_ik(self.arm, hand, q + carried, restarts=0)
            solved = np.asarray(result.q)
            jump = float(np.abs(solved - path[-1] - (q - previous)).max())
            if not result.success or jump > MAX_IK_JUMP_RAD:
                why = f"a jump of {jump:.2f} rad" if result.success else "no solution"
                raise IkFailedError(f"{self.arm} arm: IK along the corrected path at sample {k}: {why}", k)
            path.append(solved)
            carried, previous = solved - q, q
        return np.array(path), planned_ns

    def _ahead(self, trajectory: JointTrajectory) -> tuple[np.ndarray, np.ndarray, int]:
        """The planned sample the arm is at, the samples after it and the planned time they take.

        A later step starts where the step before it ended, at its first point. The request's own step
        may be well under way (1.4 s into a carry): the arm is at the planned sample nearest its joints,
        and the offset carried into the IK is measured from there, not from the step's first point, which
        the arm has long left behind.
        """
        samples, times = _resampled(trajectory.points)
        planned = np.vstack([trajectory.points[0].positions, samples])
        times = np.concatenate([[trajectory.points[0].t_ns], times])
        at = 0
        if not self.started:
            at = int(np.argmin(np.abs(planned - self.motion.arm_q(self.g.q)).max(axis=1)))
        ahead = planned[at + 1 :] if at + 1 < len(planned) else planned[-1:]
        return planned[at], ahead, round(times[-1] - times[at])

    def _rejoined(self, trajectory: JointTrajectory) -> np.ndarray:
        """The planned joint path with the present joint offset fading out along it: it ends as planned."""
        planned = np.array([p.positions for p in trajectory.points])
        offset = self.motion.arm_q(self.g.q) - planned[0]
        lengths = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(planned, axis=0)).max(axis=1))])
        fade = 1.0 - lengths / lengths[-1] if lengths[-1] > 0 else np.zeros(len(planned))
        return planned + fade[:, None] * offset

    def _retimed(self, path: np.ndarray, planned_ns: int) -> JointTrajectory:
        """The path timed, no faster than the planned step (a pull or a lower keeps its speed cap),
        and checked densely along the curve the twin follows; the arm ends there."""
        trajectory = time_parameterise(self.motion.joint_names, path, self.g.limits)
        if trajectory.points[-1].t_ns < planned_ns:
            slowed = self.g.limits.slowed(trajectory.points[-1].t_ns / planned_ns)
            trajectory = time_parameterise(self.motion.joint_names, path, slowed)
        check = check_trajectory(trajectory, self.g.limits, self.g.scene, self.g.q, step_rad=CHECK_STEP_RAD)
        if check.collision is not None:
            raise PathInCollisionError(
                f"{self.arm} arm: the corrected path collides: {check.collision}", [check.collision], -1
            )
        if not check.ok:
            raise TimingError(
                f"{self.arm} arm: the corrected path exceeds its limits (velocity "
                f"x{check.velocity_ratio:.2f}, acceleration x{check.acceleration_ratio:.2f})"
            )
        self.g.q = self.motion.full(self.g.q, path[-1])
        return trajectory


def _planned_in_hand(triggers: Sequence[Trigger], g: Grounding, arm: str, name: str) -> Pose:
    """The planned grasp of ``name`` from the trigger's expected pose (world, at the observed hand)."""
    expected = _expected(triggers, name, g.pose_of(name))
    return compose(inverse(g.site(arm)), expected)


def _expected(triggers: Sequence[Trigger], name: str, observed: Pose) -> Pose:
    """Where the plan expected ``name`` (world): a trigger's expected pose, or observed less its offset."""
    for trigger in triggers:
        if name in trigger.expected:
            return trigger.expected[name]
    offset = next(t.offsets[name] for t in triggers if name in t.offsets)
    (p, q), (dp, dq) = pose_to_arrays(observed), pose_to_arrays(offset)
    return pose_from_arrays(p - dp, quat_mul(quat_conjugate(dq), q))


def _between(a: Pose, b: Pose, s: float) -> np.ndarray:
    """The transform ``s`` of the way from ``a`` to ``b`` (position lerp, orientation slerp), 4x4."""
    (pa, qa), (pb, qb) = pose_to_arrays(a), pose_to_arrays(b)
    matrix = np.eye(4)
    matrix[:3, :3] = quat_to_matrix(quat_normalise(slerp(qa, qb, s)))
    matrix[:3, 3] = pa + s * (pb - pa)
    return matrix


def _is_identity(pose: Pose, metres: float = 1e-9, radians: float = 1e-9) -> bool:
    return _close(pose, IDENTITY, metres, radians)


def _close(a: Pose, b: Pose, metres: float = 1e-3, radians: float = 1e-2) -> bool:
    (pa, qa), (pb, qb) = pose_to_arrays(a), pose_to_arrays(b)
    return float(np.linalg.norm(pa - pb)) <= metres and quat_angle(qa, qb) <= radians


def _resampled(points: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """The planned trajectory's waypoints after the first, with points between them every ADAPT_STEP_RAD
    (rows; the fractions of each segment as ``np.linspace`` gives them, built for all segments at once),
    and the time of each (ns, linear along its segment)."""
    positions = np.array([p.positions for p in points])
    times = np.array([p.t_ns for p in points], dtype=float)
    delta = np.diff(positions, axis=0)
    counts = np.maximum(1, np.ceil(np.abs(delta).max(axis=1) / ADAPT_STEP_RAD).astype(int))
    segment = np.repeat(np.arange(len(delta)), counts)
    k = np.arange(1, counts.sum() + 1) - np.repeat(np.cumsum(counts) - counts, counts)
    fraction = np.where(k == counts[segment], 1.0, k * (1.0 / counts[segment]))
    return (
        positions[segment] + fraction[:, None] * delta[segment],
        times[segment] + fraction * np.diff(times)[segment],
    )
