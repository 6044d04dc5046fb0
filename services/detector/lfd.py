"""Learning a pick-and-place from demonstrations: segments -> one joint-space DMP per action -> a plan.

After the second seed's case study (4.2): the demonstrations are segmented into <move, pick,
transport, place>, one DMP per action is learned from the demonstrations' segments, and the DMP
controllers are sequenced into a plan for a new task (other object poses). Here:

- :func:`learn` takes the action sequence most demonstrations show (idle stretches dropped) and, per
  action, the arm that moves in it (the one whose joints travel furthest), the DMP of that arm's
  joints, and where the hand ends relative to what the action works with: the object (``move``,
  ``pick``: its pose before it was touched) or the target (``transport``, ``place``). Offsets are
  world-frame positions with the hand's world orientation: the demonstrations grasp upright objects
  with one hand orientation, so the object's own yaw (a cylinder's is arbitrary) must not turn the hand.
- An action whose gripper works in the middle (``pick`` closes between reach and lift, ``place``
  opens between lower and retreat) is cut at that instant (the opening crossing halfway) into two
  *phases*, each its own DMP to its own goal: the grasp and the release are hand poses the motion
  must pass exactly, and a DMP only reaches its end point. ``move`` and ``transport`` are one phase.
- :func:`learn_demos` is the one way recorded demonstrations are learned from: segmented by a model
  directory's Action Model (the seed's pipeline) or by the true segments their manifest keeps.
- :func:`plan_for` turns it into a :class:`~common.messages.Plan` for the state observed now: each
  phase's goal is one IK solve (seeded with the joints the demonstrations ended at) of the reference's
  pose now composed with the learned offset, its motion the DMP's rollout from where the previous
  phase ended. The plan's actions and steps are named as the planner's templates name them (``pick``:
  approach, reach, close, lift; ``place``: carry, lower, open, retreat), so ``labels.toml`` gives the
  learned labels back, and they carry the annotations the executor and twin use for grasp and release
  (``binds`` on the close, ``releases`` on the open, the commanded hand pose, the object in the hand).
  Rollouts are checked against the joint limits, and the empty hand's free motion (``approach``)
  against a collision model the caller gives (``collides``: the command line uses the planner's); a
  placement whose rollout would hit something is refused, not run.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import msgspec
import numpy as np

from common.messages import (
    Action,
    Fact,
    GripperTarget,
    Header,
    JointTrajectory,
    ObservedState,
    Plan,
    Pose,
    Step,
    TrajectoryPoint,
)
from common.robot import Kinematics, load_robot
from common.robot.transforms import compose, inverse, pose_from_arrays, pose_to_arrays, quat_normalise
from services.detector.dmp import Dmp, DmpParameters, Rollout
from services.detector.errors import DetectorError
from services.detector.labels import IDLE

if TYPE_CHECKING:
    from services.detector.bundle import Bundle
    from services.detector.examples import DemoData

__all__ = [
    "ACTIONS",
    "CHECKED",
    "Collides",
    "LearnedAction",
    "LearnedTask",
    "LfdError",
    "Phase",
    "Segment",
    "action_ids",
    "learn",
    "learn_demos",
    "plan_for",
]

RATE_HZ = 100
DT = 1.0 / RATE_HZ
GRIPPER_CHANGE = 0.3
"""An opening change (0 closed .. 1 open) larger than this within an action is a gripper event."""
SETTLE_S = 0.4
"""How long a gripper step waits for the fingers (the planner's template ``gripper.settle_s``)."""
POINT_EVERY = 5
"""Rollout samples (10 ms) per trajectory point: the twin's cubic Hermite through positions and
velocities every 50 ms reproduces the rollout."""
LIMIT_MARGIN_RAD = 1e-3
CHECKED = frozenset({"approach"})
"""Steps whose every sample must be clear of every object: the free motion with nothing in the hand.
The reach and the retreat touch the object on purpose (the open jaws straddle it), and a carry's held
object would have to be attached to the hand in the collision model."""
Collides = Callable[[str, np.ndarray], str]
DETOUR = 1.5
"""A demonstration whose joints travel more than this times the median of its phase is left out of the fit."""


class LfdError(DetectorError):
    """Demonstrations that cannot be learned from, or a learned task that cannot be planned here."""


class Segment(NamedTuple):
    """A labelled stretch ``[start, stop)`` of a demonstration (the manifest's true segments are these)."""

    label: str
    start: int
    stop: int


class _Layout(NamedTuple):
    """What each learned label becomes: the plan action it is part of, its step names in order (a gripper
    step, ``close`` or ``open``, between its two phases), and what its hand poses are relative to."""

    action: str
    steps: tuple[str, ...]
    reference: str

    @property
    def motions(self) -> tuple[str, ...]:
        """The steps that move the arm: one per phase."""
        return tuple(name for name in self.steps if name not in GRIPPER_STEPS)


ACTIONS: dict[str, _Layout] = {
    "move": _Layout("pick", ("approach",), "object"),
    "pick": _Layout("pick", ("reach", "close", "lift"), "object"),
    "transport": _Layout("place", ("carry",), "target"),
    "place": _Layout("place", ("lower", "open", "retreat"), "target"),
}
"""The learnable labels, laid out as ``labels.toml`` maps the templates' steps (pick: approach = move;
reach, close, lift = pick; place: carry = transport; lower, open, retreat = place)."""
GRIPPER_STEPS = frozenset({"close", "open"})
_TRANSIT = {"approach", "carry"}
"""Steps the planner calls free motions (kind ``transit``); the others take their name as kind."""


class Phase(msgspec.Struct, frozen=True, kw_only=True):
    """One DMP of an action, to one goal: the hand at ``offset`` (m, world axes) from the reference with
    world orientation ``orientation`` (w, x, y, z); ``joints`` where the demonstrations ended (the IK
    seed); ``gripper`` the opening commanded when the phase ends (None: none); ``demos`` how many
    demonstrations its DMP was fitted to; ``fit_rad`` the RMS error of the DMP's rollouts against them
    (rad, worst joint); ``spread_m`` how far the demonstrations' end offsets lie from their mean (m, RMS)."""

    dmp: DmpParameters
    offset: list[float]
    orientation: list[float]
    joints: list[float]
    gripper: float | None = None
    demos: int
    fit_rad: float
    spread_m: float


class LearnedAction(msgspec.Struct, frozen=True, kw_only=True):
    """One learned basic action: its label, the arm that moves, what its goals are relative to, its phases."""

    label: str
    arm: str
    reference: str
    phases: list[Phase]

    @property
    def fit_rad(self) -> float:
        return max(p.fit_rad for p in self.phases)


class LearnedTask(msgspec.Struct, frozen=True, kw_only=True):
    """A task learned from demonstrations: the action sequence, one :class:`LearnedAction` each, the
    object and target it works with, and how many demonstrations agreed on the sequence (``used``)."""

    robot: str
    object: str
    target: str
    sequence: list[str]
    actions: list[LearnedAction]
    demos: int
    used: int


# -- learning -------------------------------------------------------------------------------------


def _sequence(segments: Sequence[Segment]) -> tuple[str, ...]:
    labels = [s.label for s in segments if s.label != IDLE]
    return tuple(label for i, label in enumerate(labels) if i == 0 or labels[i - 1] != label)


def _merged(segments: Sequence[Segment]) -> list[Segment]:
    """Non-idle segments, consecutive ones of one label joined."""
    out: list[Segment] = []
    for s in segments:
        if s.label == IDLE:
            continue
        if out and out[-1].label == s.label:
            out[-1] = Segment(s.label, out[-1].start, s.stop)
        else:
            out.append(Segment(*s))
    return out


class _Columns:
    """Where the features a demonstration's learning reads are, by name."""

    def __init__(self, names: Sequence[str], robot: str) -> None:
        self.index = {name: i for i, name in enumerate(names)}
        self.robot = load_robot(robot)

    def cols(self, *names: str) -> list[int]:
        missing = [n for n in names if n not in self.index]
        if missing:
            raise LfdError(f"the demonstrations' features lack {missing}")
        return [self.index[n] for n in names]

    def joints(self, arm: str) -> list[int]:
        return self.cols(*(f"{j}.pos" for j in self.robot.arm(arm).joints))

    def opening(self, trajectory: np.ndarray, arm: str) -> np.ndarray:
        info = self.robot.arm(arm)
        finger = trajectory[:, self.cols(f"{info.finger_joints[0]}.pos")[0]]
        return (finger - info.gripper_closed) / (info.gripper_open - info.gripper_closed)

    def hand(self, row: np.ndarray, arm: str) -> tuple[np.ndarray, np.ndarray]:
        values = row[self.cols(*(f"{arm}.{c}" for c in ("x", "y", "z", "qw", "qx", "qy", "qz")))]
        return values[:3].astype(float), values[3:].astype(float)

    def reference(self, row: np.ndarray, what: str) -> np.ndarray:
        present = row[self.cols(f"{what}.present")[0]]
        if present < 0.5:
            raise LfdError(f"the demonstration does not observe its {what}: its goals cannot be learned")
        return row[self.cols(*(f"{what}.{c}" for c in ("x", "y", "z")))].astype(float)


def _moving_arm(trajectories: list[np.ndarray], columns: _Columns) -> str:
    """The arm whose joints travel furthest over ``trajectories``."""
    travel = {
        arm: sum(float(np.abs(np.diff(t[:, columns.joints(arm)], axis=0)).sum()) for t in trajectories)
        for arm in columns.robot.arms
    }
    return max(travel, key=travel.get)


def _cut(piece: np.ndarray, opening: np.ndarray) -> int | None:
    """The sample where the gripper's opening crosses halfway in ``piece``, or None when it barely moves."""
    first, last = opening[0], opening[-1]
    if abs(last - first) < GRIPPER_CHANGE:
        return None
    half = (first + last) / 2
    crossed = (opening - half) * np.sign(last - first) >= 0
    return int(np.argmax(crossed))


def _typical(pieces: list[np.ndarray]) -> list[int]:
    """The demonstrations whose joints travel at most :data:`DETOUR` times the median travel: a longer one
    took a detour the others did not (a free motion planned around the other side), and averaging its
    shape into theirs would send every rollout part of the way round it."""
    travel = np.array([np.abs(np.diff(p, axis=0)).sum() for p in pieces])
    return [i for i, t in enumerate(travel) if t <= DETOUR * np.median(travel)]


def _fit_phase(pieces: list[np.ndarray], offsets: list[np.ndarray], quats: list[np.ndarray]) -> Phase:
    """One DMP through the typical demonstrations' ``pieces`` (T_k, 7); the mean of all their end
    offsets (a detour still ends where the others do)."""
    kept = _typical(pieces)
    dmp = Dmp.fit([pieces[i] for i in kept], DT)
    errors = []
    for piece in (pieces[i] for i in kept):
        rollout = dmp.rollout(piece[0], piece[-1], duration=(len(piece) - 1) * DT, dt=DT)
        n = min(len(rollout.y), len(piece))
        errors.append(np.sqrt(np.mean((rollout.y[:n] - piece[:n]) ** 2, axis=0)))
    offset = np.mean(offsets, axis=0)
    aligned = [q if np.dot(q, quats[0]) >= 0 else -q for q in quats]
    return Phase(
        dmp=dmp.params,
        offset=offset.tolist(),
        orientation=quat_normalise(np.mean(aligned, axis=0)).tolist(),
        joints=np.mean([p[-1] for p in pieces], axis=0).tolist(),
        demos=len(kept),
        fit_rad=float(np.max(np.mean(errors, axis=0))),
        spread_m=float(np.sqrt(np.mean([np.sum((o - offset) ** 2) for o in offsets]))),
    )


def _learn_action(
    label: str, trajectories: list[np.ndarray], spans: list[Segment], columns: _Columns
) -> LearnedAction:
    layout = ACTIONS[label]
    pieces = [t[s.start : s.stop] for t, s in zip(trajectories, spans, strict=True)]
    arm = _moving_arm(pieces, columns)
    cuts = [_cut(p, columns.opening(p, arm)) for p in pieces]
    gripping = len(layout.motions) == 2
    if gripping and any(c is None or c < 3 or c > len(p) - 3 for c, p in zip(cuts, pieces, strict=True)):
        raise LfdError(f"the {label} segments of some demonstrations show no gripper event to cut at")
    if not gripping and any(c is not None for c in cuts):
        raise LfdError(f"the {label} segments of some demonstrations work the gripper; {label} must not")
    bounds = [[(0, c), (c, len(p))] if gripping else [(0, len(p))] for c, p in zip(cuts, pieces, strict=True)]
    phases = []
    for k in range(len(bounds[0])):
        joints, offsets, quats = [], [], []
        for t, s, b in zip(trajectories, spans, bounds, strict=True):
            a, e = s.start + b[k][0], s.start + b[k][1]
            joints.append(t[a:e, columns.joints(arm)].astype(float))
            position, quat = columns.hand(t[e - 1], arm)
            offsets.append(position - columns.reference(t[s.start], layout.reference))
            quats.append(quat)
        phase = _fit_phase(joints, offsets, quats)
        if gripping and k == 0:
            closing = columns.opening(pieces[0], arm)[-1] < columns.opening(pieces[0], arm)[0]
            phase = msgspec.structs.replace(phase, gripper=0.0 if closing else 1.0)
        phases.append(phase)
    return LearnedAction(label=label, arm=arm, reference=layout.reference, phases=phases)


def learn(
    trajectories: Sequence[np.ndarray],
    segmentations: Sequence[Sequence[Segment]],
    feature_names: Sequence[str],
    *,
    robot: str = "openarm",
    object: str,
    target: str,
) -> LearnedTask:
    """Learn from demonstrations (each (T_k, F) at 100 Hz) and their segmentations (module docstring).

    ``object`` and ``target`` name what the demonstrations work with (their feature context).
    """
    if not trajectories or len(trajectories) != len(segmentations):
        raise LfdError(
            f"need demonstrations and one segmentation each; got {len(trajectories)} and {len(segmentations)}"
        )
    sequences = [_sequence(s) for s in segmentations]
    sequence, _ = Counter(sequences).most_common(1)[0]
    unknown = [label for label in sequence if label not in ACTIONS]
    if not sequence or unknown:
        raise LfdError(
            f"the demonstrations' sequence {list(sequence)} has labels no plan step is learned for "
            f"({unknown or 'empty'}); learnable: {', '.join(ACTIONS)}"
        )
    used = [i for i, s in enumerate(sequences) if s == sequence]
    columns = _Columns(feature_names, robot)
    trajs = [np.asarray(trajectories[i]) for i in used]
    spans = [_merged(segmentations[i]) for i in used]
    actions = [
        _learn_action(label, trajs, [s[k] for s in spans], columns) for k, label in enumerate(sequence)
    ]
    return LearnedTask(
        robot=robot,
        object=object,
        target=target,
        sequence=list(sequence),
        actions=actions,
        demos=len(trajectories),
        used=len(used),
    )


def learn_demos(demos: DemoData, bundle: Bundle | None = None) -> LearnedTask:
    """The task learned from recorded demonstrations (``cli.detector.collect.store.Demos``): segmented by
    ``bundle``'s Action Model, its outputs named by ``action.pt``'s labels, or with ``bundle`` None by the
    true segments the manifest keeps; the robot, object and target are the manifest's. A directory
    without an Action Model, or one reading other features than the demonstrations, is refused."""
    manifest = demos.manifest
    if bundle is None:
        segmentations = [[Segment(*s) for s in demo] for demo in demos.segments]
    else:
        segmentations = _segmented(demos, bundle)
    context = manifest["demos"][0]["context"]
    return learn(
        demos.trajectories,
        segmentations,
        manifest["features"],
        robot=manifest["robot"],
        object=context["object"],
        target=context["target"],
    )


def _segmented(demos: DemoData, bundle: Bundle) -> list[list[Segment]]:
    # imported here: segmenting runs the Action Model (torch), planning a learned task does not
    from services.detector.segmentation import segment

    action, labels = bundle.segmenter()
    if bundle.features != tuple(demos.manifest["features"]):
        raise LfdError(
            f"{bundle.path}: its models read other features than the demonstrations record "
            "(record them with this code's `rtamp detector demos`, or train on them)"
        )
    return [
        [Segment(labels[s.label], s.start, s.end) for s in segment(action, trajectory).segments]
        for trajectory in demos.trajectories
    ]


# -- planning -------------------------------------------------------------------------------------


class _State:
    """What the plan holds as it is built: each arm's joints, which hand holds the object, and how."""

    def __init__(self, task: LearnedTask, observed: ObservedState, kinematics: Kinematics) -> None:
        self.task, self.kin = task, kinematics
        names = list(observed.joints.names)
        positions = dict(zip(names, observed.joints.positions, strict=True))
        self.q = {
            arm: np.array([positions[j] for j in kinematics.description.arm(arm).joints])
            for arm in kinematics.description.arms
        }
        self.objects = dict(observed.objects)
        self.holder = ""
        self.in_hand: Pose | None = None
        self.standing = True

    def reference(self, what: str) -> np.ndarray:
        name = {"object": self.task.object, "target": self.task.target}[what]
        if name not in self.objects:
            raise LfdError(f"the observed state has no {name!r} ({what}); objects: {', '.join(self.objects)}")
        return pose_to_arrays(self.objects[name])[0]

    def site(self, arm: str) -> Pose:
        return self.kin.fk(arm, self.q[arm])


def _goal(state: _State, action: LearnedAction, phase: Phase) -> np.ndarray:
    position = state.reference(action.reference) + np.asarray(phase.offset)
    pose = pose_from_arrays(position, phase.orientation)
    result = state.kin.solve_ik(action.arm, pose, phase.joints)
    if not result.success:
        raise LfdError(
            f"{action.label}: no IK for the {action.arm} hand at {np.round(position, 3).tolist()} "
            f"(misses by {result.position_error_m * 1000:.1f} mm, {result.orientation_error_rad:.3f} rad)"
        )
    return np.array(result.q)


def _rollout(state: _State, action: LearnedAction, dmp: DmpParameters, goal: np.ndarray) -> Rollout:
    """The DMP's rollout (T, 7) from the arm's joints now to ``goal``, every 10 ms; within the limits."""
    rollout = Dmp(dmp).rollout(state.q[action.arm], goal, dt=DT)
    joints = state.kin.description.arm(action.arm).joints
    for name, (low, high), values in zip(
        joints, state.kin.joint_limits(action.arm), rollout.y.T, strict=True
    ):
        if values.min() < low - LIMIT_MARGIN_RAD or values.max() > high + LIMIT_MARGIN_RAD:
            raise LfdError(
                f"{action.label}: the DMP's rollout takes {name} to [{values.min():.3f}, {values.max():.3f}] "
                f"rad, beyond its limits [{low:.3f}, {high:.3f}]"
            )
    return rollout


def _checked(rollout: Rollout, action: LearnedAction, collides: Collides | None) -> Rollout:
    """``rollout``, unless ``collides`` finds it hits something: then an :class:`LfdError` saying what."""
    hit = collides(action.arm, rollout.y) if collides is not None else ""
    if hit:
        raise LfdError(f"{action.label}: the DMP's rollout for this placement hits {hit}")
    return rollout


def _trajectory(state: _State, action: LearnedAction, rollout: Rollout) -> JointTrajectory:
    joints = state.kin.description.arm(action.arm).joints
    keep = sorted({*range(0, len(rollout.t), POINT_EVERY), len(rollout.t) - 1})
    points = [
        TrajectoryPoint(round(rollout.t[i] * 1e9), rollout.y[i].tolist(), rollout.yd[i].tolist())
        for i in keep
    ]
    state.q[action.arm] = rollout.y[-1]
    return JointTrajectory(list(joints), points)


def _annotations(state: _State, arm: str) -> dict:
    """What a step assumes (as the planner's steps state it): the hand where the step leaves it, the
    object in the hand that holds it or where it stands until it is taken, the target where it stands."""
    task = state.task
    objects = {task.target: state.objects[task.target]}
    facts = []
    if state.holder:
        facts.append(Fact("bound", (task.object, state.holder)))
    elif state.standing:
        objects[task.object] = state.objects[task.object]
    return {
        "commanded_ee": {arm: state.site(arm)},
        "expected_objects": objects,
        "expected_in_hand": {task.object: state.in_hand} if state.holder else {},
        "expected_facts": facts,
    }


def _steps(state: _State, action_id: str, action: LearnedAction, collides: Collides | None) -> list[Step]:
    layout = ACTIONS[action.label]
    steps = []
    for phase, name in zip(action.phases, layout.motions, strict=True):
        check = collides if name in CHECKED and not state.holder else None
        rollout = _checked(_rollout(state, action, phase.dmp, _goal(state, action, phase)), action, check)
        trajectory = _trajectory(state, action, rollout)
        kind = "transit" if name in _TRANSIT else name
        steps.append(
            Step(
                id=f"{action_id}.{name}",
                kind=kind,
                arm=action.arm,
                trajectory=trajectory,
                duration_ns=trajectory.points[-1].t_ns,
                **_annotations(state, action.arm),
            )
        )
        if phase.gripper is not None:
            steps.append(_gripper_step(state, action_id, action.arm, phase.gripper))
    return steps


def _gripper_step(state: _State, action_id: str, arm: str, opening: float) -> Step:
    """Close on the object (it is bound to the hand from this step on) or open and let it go (it is
    settling then: no pose is stated for it)."""
    task = state.task
    closing = opening < 0.5
    if closing:
        state.holder, state.standing = arm, False
        state.in_hand = compose(inverse(state.site(arm)), state.objects[task.object])
    else:
        state.holder, state.in_hand = "", None
    name = "close" if closing else "open"
    return Step(
        id=f"{action_id}.{name}",
        kind=name,
        arm=arm,
        gripper=GripperTarget(arm, opening),
        duration_ns=round(SETTLE_S * 1e9),
        binds={task.object: arm} if closing else {},
        releases=[] if closing else [task.object],
        **_annotations(state, arm),
    )


def _support(observed: ObservedState, obj: str) -> str:
    return next(
        (f.args[1] for f in observed.facts if f.value and f.predicate == "on" and f.args[0] == obj), ""
    )


def _groups(task: LearnedTask) -> list[tuple[str, list[LearnedAction]]]:
    """The learned actions grouped into the plan's actions (``move, pick`` -> one ``pick``)."""
    groups: list[tuple[str, list[LearnedAction]]] = []
    for learned in task.actions:
        name = ACTIONS[learned.label].action
        if groups and groups[-1][0] == name and learned.label not in {a.label for a in groups[-1][1]}:
            groups[-1][1].append(learned)
        else:
            groups.append((name, [learned]))
    return groups


def action_ids(task: LearnedTask) -> list[str]:
    """The id of the plan action each learned action becomes a part of (``a0`` for move and pick)."""
    return [f"a{index}" for index, (_, members) in enumerate(_groups(task)) for _ in members]


def _actions(
    task: LearnedTask, state: _State, observed: ObservedState, collides: Collides | None
) -> list[Action]:
    actions = []
    for index, (name, members) in enumerate(_groups(task)):
        action_id = f"a{index}"
        arm = members[0].arm
        steps = [step for learned in members for step in _steps(state, action_id, learned, collides)]
        if name == "pick":
            args = {"a": arm, "o": task.object, "s": _support(observed, task.object) or "table"}
            effects = [Fact("bound", (task.object, arm))]
        else:
            args = {"a": arm, "o": task.object, "s": task.target}
            effects = [Fact("on", (task.object, task.target)), Fact("bound", (task.object, arm), False)]
        actions.append(Action(id=action_id, name=name, args=args, effects=effects, steps=steps))
    return actions


def plan_for(
    task: LearnedTask,
    observed: ObservedState,
    kinematics: Kinematics,
    *,
    plan_id: str = "lfd",
    header: Header | None = None,
    collides: Collides | None = None,
) -> Plan:
    """The plan of DMP-controlled actions that does ``task`` from the state ``observed`` (module docstring).

    ``collides(arm, samples)`` (the arm's joints (T, 7), every 10 ms) says what the first colliding
    sample hits (``""``: nothing); with it, the free motions of :data:`CHECKED` are checked. An object
    or target the state lacks, a goal without IK, a rollout beyond a joint limit or one that hits
    something is an :class:`LfdError` naming the action.
    """
    state = _State(task, observed, kinematics)
    for what in ("object", "target"):
        state.reference(what)
    actions = _actions(task, state, observed, collides)
    goal = [Fact("on", (task.object, task.target))]
    return Plan(header=header or observed.header, plan_id=plan_id, revision=0, goal=goal, actions=actions)
