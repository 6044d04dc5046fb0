"""The state a plan is grounded in, and the steps built from it, one motion or gripper command at a time.

A :class:`Grounding` follows the plan as it is built: the robot's joints after
the last step, where each free object stands, which hand holds what (and the
object's pose in that hand's grasp-site frame), and the symbolic facts. Each
step it builds is planned from that state in the collision scene as it is then
(held objects attached to their hands), time-parameterised, re-checked densely
along the curve the twin will follow, and annotated with what the plan assumes
while it runs. Templates (:mod:`.actions`) only say which steps, and where to.

An action can also be resumed at one of its steps (a reaction re-planning the
rest of the action that was running): the template runs as usual, but the steps
before that one are not built, since the robot has done them, and the state
changes it makes before it (an object taken into the hand, one let go) must
agree with the observed state the grounding started from. The steps from there
on are planned from the observed joints, so a target relative to where the hand
is (the lift above the grasp) is relative to where it really is.

A step that cannot be built raises the :class:`~services.planner.errors.GeometryError`
of the layer below; :attr:`Grounding.step_id` then names the step it was building.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence

import numpy as np

from common.messages import Fact, GripperTarget, JointTrajectory, ObjectDescription, Pose, Quat, Step
from common.robot.transforms import compose, inverse, pose_from_arrays, pose_to_arrays, quat_rotate
from services.planner.errors import (
    GeometryError,
    GoalInCollisionError,
    IkFailedError,
    PathInCollisionError,
    TimingError,
)
from services.planner.motion import ArmMotion, JointPath
from services.planner.scene_model import SceneModel
from services.planner.templates.params import TemplateParams
from services.planner.timing import DEFAULT_LIMITS, Limits, check_trajectory, time_parameterise

__all__ = ["Grounding"]

DENSE_STEP_RAD = 0.1
"""Free motions are resampled this finely before timing (see :func:`_densified`)."""
IK_TRIES = 6
"""Transit goals: IK from the arm's present joints, then from this many seeded random starts."""


class Grounding:
    """One plan's geometric state and the steps built so far for the action being grounded."""

    def __init__(
        self,
        scene: SceneModel,
        params: TemplateParams,
        *,
        orientation: Quat,
        objects: Mapping[str, ObjectDescription],
        lineage: Callable[[str], Sequence[str]],
        zones: Mapping[str, Sequence[float]],
        facts: Iterable[Fact],
        tracked: Iterable[str] = (),
        seed: int = 1,
        budget_s: float = 1.0,
        limits: Limits = DEFAULT_LIMITS,
    ) -> None:
        self.scene, self.params, self.orientation = scene, params, orientation
        self.objects, self.lineage, self.limits, self.budget_s = dict(objects), lineage, limits, budget_s
        self.zones = {name: tuple(float(v) for v in p) for name, p in zones.items()}
        self.motions = {arm: ArmMotion(scene, arm, seed=seed) for arm in scene.kin.description.arms}
        self.q = scene.q_full()
        self.poses = {name: obj.pose for name, obj in self.objects.items()}
        self.rest = dict(self.poses)
        self.in_hand: dict[str, tuple[str, Pose]] = {}
        self.facts = {f for f in facts if f.value}
        self.observed_facts = frozenset(self.facts)
        self.tracked = set(tracked)
        self.watched: set[str] = set()
        self.steps: list[Step] = []
        self.action_id, self.step_id, self.resume_at = "", "", ""
        self._loose: list[tuple[str, str]] = []

    # -- actions ---------------------------------------------------------------------------------

    def begin(self, action_id: str, watched: Iterable[str], *, resume_at: str = "") -> None:
        """Start grounding an action: its steps are numbered under ``action_id``; ``watched`` are the
        objects whose poses its steps state (the action's arguments that are objects).

        ``resume_at`` (a step id of the action) resumes it there: the steps before it are skipped
        (not planned, not kept, the joints unchanged), see :meth:`hold` and :meth:`let_go`.
        """
        self.action_id, self.steps, self.resume_at = action_id, [], resume_at
        self.watched = {name for name in watched if name in self.tracked}

    def finish(self, effects: Iterable[Fact]) -> list[Step]:
        """The action's steps; its symbolic effects now hold (they are the task layer's to state)."""
        if self.resume_at:
            raise GeometryError(f"action {self.action_id} has no step {self.resume_at} to resume at")
        for effect in effects:
            (self.facts.add if effect.value else self.facts.discard)(Fact(effect.predicate, effect.args))
        for a, b in self._loose:
            self.scene.forbid(a, b)
        self._loose = []
        return self.steps

    # -- poses -----------------------------------------------------------------------------------

    def site(self, arm: str) -> Pose:
        """Where ``arm``'s grasp site is after the last step (world)."""
        return self.scene.kin.fk(arm, self.motions[arm].arm_q(self.q))

    def centre(self, name: str) -> np.ndarray:
        """Where free object ``name``'s centre is now, or where its hand holds it (world, m)."""
        return pose_to_arrays(self.pose_of(name))[0]

    def pose_of(self, name: str) -> Pose:
        if name in self.in_hand:
            arm, transform = self.in_hand[name]
            return compose(self.site(arm), transform)
        return self.poses[name]

    def in_hand_pose(self, name: str, arm: str) -> Pose:
        """``name``'s pose in ``arm``'s grasp-site frame: how the hand holds it (or, an action resumed
        after the hand let it go, how it stands from the hand now)."""
        return compose(inverse(self.site(arm)), self.pose_of(name))

    def zone(self, name: str) -> tuple[float, float, float]:
        """A zone's position in the air (world, m), from the reach table."""
        return self.zones[name]

    def resting_pose(self, name: str) -> Pose:
        """Where ``name`` last stood: a placed object stands upright as it stood before it was picked."""
        return self.rest[name]

    def hand(self, position: Sequence[float], orientation: Quat | None = None) -> Pose:
        """A grasp-site pose at ``position`` with the templates' hand orientation (or ``orientation``)."""
        quat = orientation or self.orientation
        return pose_from_arrays(position, (quat.w, quat.x, quat.y, quat.z))

    def along_hand(self, pose: Pose, distance_m: float) -> Pose:
        """``pose`` moved ``distance_m`` along its own approach axis (negative: back, away from the grip)."""
        position, quat = pose_to_arrays(pose)
        step = quat_rotate(quat, self.params.approach_axis) * distance_m
        return pose_from_arrays(position + step, quat)

    # -- steps -----------------------------------------------------------------------------------

    def transit(self, name: str, arm: str, goal: Pose | np.ndarray, **notes) -> Step | None:
        """A free joint-space motion (OMPL) of ``arm`` to a grasp-site pose or to joint values.

        Each step method returns None for a step before the one the action resumes at.
        """
        if self._skipped(name):
            return None
        motion = self.motions[arm]
        target = self._free_ik(motion, goal) if isinstance(goal, Pose) else np.asarray(goal, dtype=float)
        path = motion.plan(self.q, target, budget_s=self.budget_s)
        try:
            return self._move("transit", name, path, **notes)
        except PathInCollisionError:
            return self._move("transit", name, _densified(path), **notes)

    def line(
        self,
        name: str,
        arm: str,
        goals: Sequence[Pose],
        *,
        kind: str = "",
        speed_m_s: float | None = None,
        **notes,
    ) -> Step | None:
        """A Cartesian motion of ``arm``'s grasp site through ``goals`` in turn, straight between them;
        no faster than ``speed_m_s`` along the line when given (a pull the hand must feel)."""
        if self._skipped(name):
            return None
        motion, q = self.motions[arm], self.q.copy()
        waypoints, length, at = [motion.arm_q(q)], 0.0, pose_to_arrays(self.site(arm))[0]
        for goal in goals:
            path = motion.line(q, goal)
            waypoints += list(path.waypoints[1:])
            q = motion.full(q, path.goal)
            length, at = length + float(np.linalg.norm(pose_to_arrays(goal)[0] - at)), pose_to_arrays(goal)[0]
        path = JointPath(arm, motion.joint_names, np.array(waypoints))
        shortest_s = length / speed_m_s if speed_m_s else 0.0
        return self._move(kind or name, name, path, shortest_s=shortest_s, **notes)

    def gripper(self, name: str, arm: str, opening: float, **notes) -> Step | None:
        """Open or close ``arm``'s gripper, and wait for the fingers to get there."""
        if self._skipped(name):
            return None
        settle_ns = round(self.params.gripper.settle_s * 1e9)
        target = GripperTarget(arm, opening)
        return self._add(name, name, arm, gripper=target, duration_ns=settle_ns, **notes)

    def dwell(self, name: str, arm: str, seconds: float, **notes) -> Step | None:
        """Hold still for ``seconds`` (contents running out of a tipped cup)."""
        if self._skipped(name):
            return None
        return self._add(name, name, arm, duration_ns=round(seconds * 1e9), **notes)

    # -- holding ---------------------------------------------------------------------------------

    def hold(self, name: str, arm: str) -> None:
        """``arm``'s hand now holds ``name`` where it is: the scene attaches it, the facts say so.

        Nothing changes when that hand holds it already. Before the step an action resumes at, the
        hand has taken it: the observed state must say so (``bound``), or the rest cannot be planned.
        """
        if self.in_hand.get(name, ("",))[0] == arm:
            return
        if self.resume_at and Fact("bound", (name, arm)) not in self.observed_facts:
            raise GeometryError(
                f"cannot resume at {self.resume_at}: the {arm} hand has taken {name} by then, "
                f"but the observed state does not have it bound to that hand"
            )
        if name in self.in_hand:
            giver = self.in_hand[name][0]
            self.scene.detach(name, self.q)
            self.facts.discard(Fact("bound", (name, giver)))
            self.facts.add(Fact("free", (giver,)))
        self.in_hand[name] = (arm, compose(inverse(self.site(arm)), self.pose_of(name)))
        self.poses.pop(name, None)
        self.scene.attach(name, arm, self.q)
        self.facts = {f for f in self.facts if not (f.predicate == "on" and f.args[0] == name)}
        self.facts -= {Fact("free", (arm,))}
        self.facts.add(Fact("bound", (name, arm)))

    def take_up(self, name: str, arm: str) -> None:
        """``arm`` holds ``name`` where it is (it held it when planning started, or a policy replays
        a grasp): whatever the object touches now (the table it was picked from) it may go on
        touching until the end of the action, which takes it away (:meth:`finish`)."""
        self.hold(name, arm)
        if not self.scene.in_collision(self.q):
            return
        for contact in self.scene.collisions(self.q):
            if name in (contact.a, contact.b):
                other = contact.b if contact.a == name else contact.a
                if other in self.objects:
                    self.scene.allow(name, other)
                    self._loose.append((name, other))

    def let_go(self, name: str, rest: Pose) -> None:
        """The hand lets ``name`` go; it comes to rest at ``rest`` (world).

        Before the step an action resumes at, an object no hand holds any more was let go already:
        it stays where it was observed.
        """
        if name not in self.in_hand:
            if self.resume_at:
                return
            held = ", ".join(self.in_hand) or "nothing"
            raise GeometryError(f"{name} is in no hand to let go; held: {held}")
        arm, _ = self.in_hand.pop(name)
        self.scene.detach(name, self.q)
        self.scene.set_pose(name, rest)
        self.poses[name] = self.rest[name] = rest
        self.facts.discard(Fact("bound", (name, arm)))
        self.facts.add(Fact("free", (arm,)))

    # -- internals -------------------------------------------------------------------------------

    def _id(self, name: str) -> str:
        return f"{self.action_id}.{name}"

    def _skipped(self, name: str) -> bool:
        """Name the step being built; True while it comes before the step the action resumes at."""
        self.step_id = self._id(name)
        if self.step_id == self.resume_at:
            self.resume_at = ""
        return bool(self.resume_at)

    def _free_ik(self, motion: ArmMotion, goal: Pose) -> np.ndarray:
        """Joint values reaching ``goal`` that collide with nothing: from the present joints first, then
        from seeded random starts within the limits (repeatable)."""
        rng = np.random.default_rng(motion.seed)
        lower, upper = motion.limits.T
        starts = [motion.arm_q(self.q)] + [rng.uniform(lower, upper) for _ in range(IK_TRIES)]
        contacts = []
        for start in starts:
            result = self.scene.kin.solve_ik(motion.arm, goal, start, restarts=0)
            if not result.success:
                continue
            q = motion.full(self.q, result.q)
            if not self.scene.in_collision(q):
                return np.array(result.q)
            contacts = contacts or self.scene.collisions(q)
        if contacts:
            raise GoalInCollisionError(
                f"{motion.arm} arm: every IK solution for {_where(goal)} collides: "
                + "; ".join(map(str, contacts[:3])),
                contacts,
            )
        raise IkFailedError(f"{motion.arm} arm: no IK for {_where(goal)} from {len(starts)} starts", 0)

    def _move(self, kind: str, name: str, path: JointPath, *, shortest_s: float = 0.0, **notes) -> Step:
        """The path timed (taking at least ``shortest_s``), re-checked, and added as a step."""
        trajectory = time_parameterise(path.joint_names, path.waypoints, self.limits)
        duration_s = trajectory.points[-1].t_ns * 1e-9
        if duration_s < shortest_s:
            slowed = self.limits.slowed(duration_s / shortest_s)
            trajectory = time_parameterise(path.joint_names, path.waypoints, slowed)
        self._recheck(path.arm, trajectory)
        self.q = self.motions[path.arm].full(self.q, trajectory.points[-1].positions)
        return self._add(kind, name, path.arm, trajectory=trajectory, **notes)

    def _recheck(self, arm: str, trajectory: JointTrajectory) -> None:
        """The curve the twin follows (not only the planned polyline) is within limits and free."""
        check = check_trajectory(trajectory, self.limits, self.scene, self.q)
        if check.collision is not None:
            raise PathInCollisionError(
                f"{arm} arm: the timed trajectory collides: {check.collision}", [check.collision], -1
            )
        if check.velocity_ratio > 1.0 or check.acceleration_ratio > 1.0:
            raise TimingError(
                f"{arm} arm: trajectory exceeds its limits (velocity x{check.velocity_ratio:.2f}, "
                f"acceleration x{check.acceleration_ratio:.2f})"
            )

    def _add(
        self,
        kind: str,
        name: str,
        arm: str,
        *,
        trajectory: JointTrajectory | None = None,
        gripper: GripperTarget | None = None,
        duration_ns: int = 0,
        binds: Mapping[str, str] | None = None,
        releases: Sequence[str] = (),
        settling: Iterable[str] = (),
        uncertain: Iterable[Fact] = (),
        monitors: Sequence[str] = (),
        may_end_early: bool = False,
    ) -> Step:
        """The step with what the plan assumes while it runs.

        ``settling`` objects are in transition (dropping from an opening hand):
        the step states neither their pose nor facts about them; ``uncertain``
        facts are ones the step itself changes (``connected`` during a pull).
        """
        if trajectory is not None:
            duration_ns = trajectory.points[-1].t_ns
        hidden = set(settling)
        dropped = set(uncertain)
        step = Step(
            id=self._id(name),
            kind=kind,
            arm=arm,
            trajectory=trajectory,
            gripper=gripper,
            duration_ns=duration_ns,
            binds=dict(binds or {}),
            releases=list(releases),
            expected_objects={n: self.poses[n] for n in sorted(self.watched - hidden) if n in self.poses},
            expected_in_hand={n: t for n, (_, t) in sorted(self.in_hand.items()) if n not in hidden},
            commanded_ee={arm: self.site(arm)},
            expected_facts=self._expected_facts(hidden, dropped),
            monitors=list(monitors),
            may_end_early=may_end_early,
        )
        self.steps.append(step)
        return step

    def _expected_facts(self, hidden: set[str], dropped: set[Fact]) -> list[Fact]:
        shown = set(self.params.expected_predicates)
        return sorted(
            (
                f
                for f in self.facts
                if f.predicate in shown and f not in dropped and not (hidden & set(f.args))
            ),
            key=str,
        )


def _densified(path: JointPath, step_rad: float = DENSE_STEP_RAD) -> JointPath:
    """``path`` with points inserted every ``step_rad``: the timed curve then hugs its straight segments.

    Between far-apart waypoints a cubic Hermite segment bows away from the
    line OMPL checked; on a straight run of close points it is the line.
    """
    points = [path.waypoints[0]]
    for a, b in zip(path.waypoints[:-1], path.waypoints[1:], strict=True):
        count = max(1, int(np.ceil(np.abs(b - a).max() / step_rad)))
        points += [a + s * (b - a) for s in np.linspace(0.0, 1.0, count + 1)[1:]]
    return JointPath(path.arm, path.joint_names, np.array(points), path.planning_s, path.checks)


def _where(pose: Pose) -> str:
    p = pose.position
    return f"({p.x:.3f}, {p.y:.3f}, {p.z:.3f})"
