"""One geometric template per symbolic action of :file:`domain/manipulation.pddl`.

A template turns a ground action into steps on a :class:`~.grounding.Grounding`:
where the hand goes (from the objects' poses, the template parameters and the
hand orientation), which segments are free motions (OMPL) and which straight
Cartesian lines, and when the gripper works. Arguments are positional, in the
order of the action's PDDL parameters. Nothing here knows a scene.

Collision allowances follow the contact the step makes on purpose: the open
jaws straddle the object from the approach on, a lifted object leaves its
support, a released object stays between the jaws until the hand backs off.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import msgspec
import numpy as np

from common.messages import Action, Pose, Quat
from common.robot.transforms import (
    compose,
    pose_from_arrays,
    pose_to_arrays,
    quat_from_axis_angle,
    quat_mul,
    quat_rotate,
)
from services.planner.errors import DomainError, GeometryError, GroundingError
from services.planner.reachability import half_height
from services.planner.symbolic import GroundAction
from services.planner.templates.grounding import Grounding

__all__ = ["TEMPLATES", "Template", "ground", "template_for"]

Template = Callable[..., None]
UP = np.array([0.0, 0.0, 1.0])


def pick(g: Grounding, arm: str, obj: str, support: str) -> None:
    """Stand off, move straight in, close, lift straight up."""
    _take(g, arm, obj, support)
    g.line("lift", arm, [_shifted(g.site(arm), g.params.pick.lift_m * UP)])
    g.scene.forbid(obj, support)


def grasp(g: Grounding, arm: str, plug: str, socket: str) -> None:
    """Stand off, move straight in, close: the plug stays seated until it is pulled."""
    _take(g, arm, plug, socket)


def _take(g: Grounding, arm: str, obj: str, support: str) -> None:
    params = g.params.pick
    depth = params.depth((obj, *g.lineage(obj)))
    grip = g.along_hand(g.hand(g.centre(obj)), depth)
    g.transit("approach", arm, g.along_hand(grip, -params.standoff_m))
    g.scene.allow(obj, arm)
    g.line("reach", arm, [grip])
    g.gripper("close", arm, g.params.gripper.closed, binds={obj: arm})
    g.hold(obj, arm)
    g.scene.allow(obj, support)


def place(g: Grounding, arm: str, obj: str, surface: str) -> None:
    """Transit above the surface, lower straight, open, back off along the hand.

    The hand keeps the templates' orientation; the object lands with its centre
    over the surface's middle, as it hangs in the hand (upright if it was
    picked upright, turned only about the vertical by a handover).
    """
    params = g.params.place
    held = g.in_hand_pose(obj, arm)
    site = _site_putting(g, held, _standing_on(g, obj, surface) + params.clearance_m * UP)
    g.transit("carry", arm, _shifted(site, params.above_m * UP))
    g.line("lower", arm, [site], speed_m_s=params.lower_speed_m_s)
    rest = compose(site, held)
    g.let_go(obj, _shifted(rest, -params.clearance_m * UP))
    g.gripper("open", arm, g.params.gripper.open, releases=[obj], settling=[obj])
    g.line("retreat", arm, [g.along_hand(g.site(arm), -params.retreat_m)])
    g.scene.forbid(obj, arm)


def pour(g: Grounding, arm: str, container: str, receptacle: str) -> None:
    """Transit beside and above the opening with the hand yawed, roll it over in turns, let it run out."""
    params = g.params.pour
    spout = g.centre(receptacle) + np.asarray(params.at)
    g.transit("carry", arm, g.hand(spout, _turned(g, params.yaw_deg, 0.0)))
    rolls = [g.hand(spout, _turned(g, params.yaw_deg, roll)) for roll in params.rolls_deg]
    g.line("roll", arm, rolls)
    g.dwell("dwell", arm, params.dwell_s)


def pull(g: Grounding, arm: str, plug: str, socket: str) -> None:
    """Straight back along the hand; the disconnect monitor may end the step once the plug is out."""
    back = g.along_hand(g.site(arm), -g.params.pull.distance_m)
    connected = g.facts & {f for f in g.facts if f.predicate == "connected" and plug in f.args}
    g.line(
        "pull",
        arm,
        [back],
        speed_m_s=g.params.pull.speed_m_s,
        monitors=["disconnect"],
        may_end_early=True,
        uncertain=connected,
    )
    g.scene.forbid(plug, socket)


def handover(g: Grounding, giver: str, taker: str, obj: str, zone: str) -> None:
    """The giver brings the object to the zone, the taker grasps it above the giver's hand, the giver
    lets go and backs off. Each hand is yawed away from the other arm, so the forearms do not meet and
    the hand axes meet wide apart: the giver's loaded wrist leans the object towards where its hand
    points, and the taker's jaws square a lean across their hand axis as they close, not one along it."""
    params = g.params.handover
    held = g.in_hand_pose(obj, giver)
    centre = np.asarray(g.zone(zone)) + np.asarray(params.object_at)
    give = g.hand((0.0, 0.0, 0.0), _turned(g, _away(g, giver, taker) * params.give_yaw_deg, 0.0))
    g.transit("bring", giver, _site_putting(g, held, centre, give.orientation))
    top = centre + (half_height(g.objects[obj]) - params.take_below_top_m) * UP
    grip = g.hand(top, _turned(g, _away(g, taker, giver) * params.take_yaw_deg, 0.0))
    g.transit("approach", taker, g.along_hand(grip, -params.standoff_m))
    g.scene.allow(obj, taker)
    g.line("reach", taker, [grip])
    g.gripper("close", taker, g.params.gripper.closed, binds={obj: taker})
    g.hold(obj, taker)
    g.scene.allow(obj, giver)
    g.gripper("open", giver, g.params.gripper.open)
    g.line("retreat", giver, [g.along_hand(g.site(giver), -params.retreat_m)])
    g.scene.forbid(obj, giver)


def home(g: Grounding, arm: str) -> None:
    """A free motion back to the arm's home joints."""
    motion = g.motions[arm]
    g.transit("home", arm, motion.arm_q(g.scene.q_full()))


TEMPLATES: dict[str, Template] = {
    "pick": pick,
    "grasp": grasp,
    "place": place,
    "pour": pour,
    "pull": pull,
    "handover": handover,
    "home": home,
}


def template_for(action: str) -> Template:
    """The template of symbolic action ``action``; a domain action without one is a :class:`DomainError`."""
    try:
        return TEMPLATES[action]
    except KeyError:
        raise DomainError(
            f"action {action!r} has no geometric template; templates: {', '.join(TEMPLATES)}"
        ) from None


def ground(g: Grounding, action: Action, *, resume_at: str = "", later: Iterable[str] = ()) -> Action:
    """``action`` with the steps its template builds on ``g`` from its present state, numbered under
    its id (only those from step ``resume_at`` on, when given: see :meth:`Grounding.begin`); its
    effects then hold. A step that cannot be built is a :class:`GroundingError` naming it.

    The steps state the poses of the action's objects and of the ``later`` ones (those the rest of
    the plan works with): the plan assumes now where the coaster is that it will put the bottle on,
    so a coaster moved during the pick is seen then, not when the place begins."""
    args = list(action.args.values())
    template = template_for(action.name)
    g.begin(action.id, [*args, *later], resume_at=resume_at)
    try:
        template(g, *args)
        steps = g.finish(action.effects)
    except GeometryError as error:
        raise GroundingError(f"{action.name}({', '.join(args)})", g.step_id, error) from error
    return msgspec.structs.replace(action, steps=steps)


def objects_of(actions: Iterable[Action | GroundAction]) -> list[str]:
    """The objects (and arms) ``actions`` take as arguments, each once, in order: a ``later`` for
    :func:`ground`."""
    return list(dict.fromkeys(v for a in actions for v in a.args.values()))


# -- helpers --------------------------------------------------------------------------------------


def _shifted(pose: Pose, delta: np.ndarray) -> Pose:
    position, quat = pose_to_arrays(pose)
    return pose_from_arrays(position + np.asarray(delta), quat)


def _standing_on(g: Grounding, obj: str, surface: str) -> np.ndarray:
    """Where ``obj``'s centre is when it stands upright on the middle of ``surface``'s top (world, m)."""
    top = g.centre(surface) + half_height(g.objects[surface]) * UP
    return top + half_height(g.objects[obj]) * UP


def _site_putting(g: Grounding, in_hand: Pose, centre: np.ndarray, orientation: Quat | None = None) -> Pose:
    """The grasp-site pose, in the templates' orientation (or ``orientation``), that puts the centre of
    an object held with transform ``in_hand`` at ``centre``."""
    hand = g.hand((0.0, 0.0, 0.0), orientation)
    offset = pose_to_arrays(compose(hand, in_hand))[0]
    return g.hand(np.asarray(centre) - offset, orientation)


def _away(g: Grounding, arm: str, other: str) -> float:
    """+1 or -1: the yaw sign that turns ``arm``'s hand axis away from ``other``'s side (from their homes)."""
    home = g.scene.q_full()
    mine = pose_to_arrays(g.scene.kin.fk(arm, g.motions[arm].arm_q(home)))[0]
    theirs = pose_to_arrays(g.scene.kin.fk(other, g.motions[other].arm_q(home)))[0]
    return 1.0 if mine[1] < theirs[1] else -1.0


def _turned(g: Grounding, yaw_deg: float, roll_deg: float) -> Quat:
    """The hand orientation yawed about world z, then rolled about its own (yawed) approach axis.

    Rolling about the approach axis tips what the jaws hold about the point between them.
    """
    base = g.orientation
    yawed = quat_mul(quat_from_axis_angle(UP, np.deg2rad(yaw_deg)), [base.w, base.x, base.y, base.z])
    axis = quat_rotate(yawed, g.params.approach_axis)
    rolled = quat_mul(quat_from_axis_angle(axis, np.deg2rad(roll_deg)), yawed)
    return pose_from_arrays((0.0, 0.0, 0.0), rolled).orientation
