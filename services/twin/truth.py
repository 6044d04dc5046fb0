"""Whether a basic action physically succeeded, from the twin's privileged state (not from what is seen).

The detector learns from executions labelled success or failure; those labels must be what really
happened, not what the observed state or the plan's symbolic effects say (the rule-based baseline
checks those). So the judge reads MuJoCo: the contacts between fingers and object, the true object and
hand poses (no noise, no perception bias), the granules inside the target, the plug's weld.

:meth:`Truth.snapshot` records that state at one instant (an execution's start and end);
:meth:`Truth.judge` compares the two for one kind of action (:data:`KINDS`):

- ``move``: the hand ends within :data:`MOVE_TOLERANCE_M` of where it was sent, and no object that no
  hand held was pushed more than :data:`KNOCK_M`;
- ``pick``: the object is between both fingers of the hand at the end and, unless it is a seated plug
  (``lift=False``), rose at least :data:`LIFT_M`;
- ``transport``: the object is still between the hand's fingers at the end and did not shift in the hand
  by more than :data:`SLIP_M` or turn by more than :data:`SLIP_RAD` (a drop or a slip fails);
- ``place``: no hand holds the object, it rests on the target surface, tilted at most :data:`TILT_RAD`;
- ``pour``: the target gained at least :data:`POUR_FRACTION` of the granules in the container at the start;
- ``pull``: the plug is out of its socket (weld released, drawn out of its seat);
- ``handover``: the taker holds the object and the giver does not.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from common.errors import ConfigError
from common.robot.transforms import quat_angle, quat_conjugate, quat_mul, quat_rotate
from services.twin.facts import ContactFacts
from services.twin.outcomes import PlugOutcome, PourOutcome
from services.twin.sim import Sim

__all__ = ["KINDS", "Judged", "Snapshot", "Truth", "Verdict"]

MOVE_TOLERANCE_M = 0.03
"""A free motion ends this close to its goal (the servos lag 1-2 cm in fast moves)."""
KNOCK_M = 0.02
LIFT_M = 0.02
SLIP_M = 0.05
"""A held object that shifts more than this in the hand has slipped (a few cm of play still place fine)."""
SLIP_RAD = np.deg2rad(20.0)
TILT_RAD = np.deg2rad(15.0)
POUR_FRACTION = 0.9

Pose7 = tuple[np.ndarray, np.ndarray]


class Verdict(NamedTuple):
    """The ground truth of one execution: success, and why it failed (empty on success)."""

    success: bool
    reason: str = ""


class Judged(NamedTuple):
    """What one execution was for: its kind, the object, the hand (the taker's, for a handover), the giver
    of a handover, the target surface or receptacle, and for a move the hand's goal position (m)."""

    kind: str
    obj: str = ""
    hand: str = ""
    giver: str = ""
    target: str = ""
    goal: tuple[float, float, float] | None = None
    lift: bool = True


@dataclass(frozen=True)
class Snapshot:
    """The privileged state at one instant: true poses, who holds what, what rests on what, contents."""

    t_ns: int
    objects: Mapping[str, Pose7]
    hands: Mapping[str, Pose7]
    held: frozenset[tuple[str, str]]
    resting: frozenset[tuple[str, str]]
    granules_in_target: int = 0
    granules_in_container: int = 0
    plugs_out: frozenset[str] = frozenset()

    def holder(self, obj: str) -> str:
        """The hand that holds ``obj`` (both fingers on it), or ``""``."""
        return next((hand for o, hand in sorted(self.held) if o == obj), "")

    def in_hand(self, obj: str, hand: str) -> Pose7:
        """``obj``'s pose in ``hand``'s frame."""
        (hp, hq), (op, oq) = self.hands[hand], self.objects[obj]
        inverse = quat_conjugate(hq)
        return quat_rotate(inverse, op - hp), quat_mul(inverse, oq)


class Truth:
    """Snapshots of a :class:`Sim`'s privileged state and the judge of basic actions (module docstring)."""

    def __init__(self, sim: Sim) -> None:
        self.sim = sim
        self._scene = None
        self._facts: ContactFacts | None = None

    def snapshot(self) -> Snapshot:
        sim = self.sim
        facts = self._contact_facts()
        contacts = facts.contacts(sim.data)
        held = facts.bound(contacts)
        resting = facts.on(contacts, {obj for obj, _ in held})
        in_target, in_container = self._granules()
        return Snapshot(
            t_ns=sim.time_ns,
            objects={name: sim.true_pose(name) for name in sim.scene.movable},
            hands={side: _site_pose(sim, arm.ee_site) for side, arm in sim.robot.arms.items()},
            held=frozenset(held),
            resting=frozenset(resting),
            granules_in_target=in_target,
            granules_in_container=in_container,
            plugs_out=self._plugs_out(),
        )

    def _contact_facts(self) -> ContactFacts:
        if self._scene is not self.sim.scene:
            self._scene, self._facts = self.sim.scene, ContactFacts(self.sim.scene)
        return self._facts

    def _granules(self) -> tuple[int, int]:
        outcome, model, data = self.sim.scene.outcome, self.sim.model, self.sim.data
        if not isinstance(outcome, PourOutcome):
            return 0, 0
        points = data.xpos[[model.body(g).id for g in outcome.granules]]
        inside = outcome.target.contains(model, data, points)
        kept = outcome.container.contains(model, data, points) & ~inside
        return int(inside.sum()), int(kept.sum())

    def _plugs_out(self) -> frozenset[str]:
        outcome = self.sim.scene.outcome
        if (
            isinstance(outcome, PlugOutcome)
            and outcome.measure(self.sim.model, self.sim.data)["plug_disconnected"]
        ):
            return frozenset({outcome.link.plug})
        return frozenset()

    def judge(self, what: Judged, before: Snapshot, after: Snapshot) -> Verdict:
        """Did the execution ``what``, from ``before`` to ``after``, achieve what its kind is for?"""
        judge = _JUDGES.get(what.kind)
        if judge is None:
            raise ConfigError(f"cannot judge {what.kind!r}; kinds: {', '.join(KINDS)}")
        if what.kind != "move" and what.obj not in after.objects:
            known = ", ".join(after.objects)
            raise ConfigError(
                f"cannot judge {what.kind}: {what.obj!r} is no movable object; objects: {known}"
            )
        return judge(what, before, after)


def _move(what: Judged, before: Snapshot, after: Snapshot) -> Verdict:
    if what.goal is not None:
        miss = float(np.linalg.norm(after.hands[what.hand][0] - np.asarray(what.goal)))
        if miss > MOVE_TOLERANCE_M:
            return Verdict(False, f"the {what.hand} hand ended {miss * 100:.1f} cm from its goal")
    free = {obj for obj in before.objects if not before.holder(obj) and not after.holder(obj)}
    for obj in sorted(free):
        moved = float(np.linalg.norm(after.objects[obj][0] - before.objects[obj][0]))
        if moved > KNOCK_M:
            return Verdict(False, f"{obj} was pushed {moved * 100:.1f} cm")
    return Verdict(True)


def _pick(what: Judged, before: Snapshot, after: Snapshot) -> Verdict:
    if (what.obj, what.hand) not in after.held:
        return Verdict(False, f"{what.obj} is not between the {what.hand} fingers")
    rose = float(after.objects[what.obj][0][2] - before.objects[what.obj][0][2])
    if what.lift and rose < LIFT_M:
        return Verdict(False, f"{what.obj} rose {rose * 100:.1f} cm, not lifted")
    return Verdict(True)


def _transport(what: Judged, before: Snapshot, after: Snapshot) -> Verdict:
    if (what.obj, what.hand) not in before.held:
        return Verdict(False, f"{what.obj} was not in the {what.hand} hand at the start")
    if (what.obj, what.hand) not in after.held:
        return Verdict(False, f"{what.obj} left the {what.hand} hand (dropped)")
    (p0, q0), (p1, q1) = before.in_hand(what.obj, what.hand), after.in_hand(what.obj, what.hand)
    shift, turn = float(np.linalg.norm(p1 - p0)), quat_angle(q0, q1)
    if shift > SLIP_M or turn > SLIP_RAD:
        return Verdict(
            False, f"{what.obj} slipped {shift * 100:.1f} cm, {np.rad2deg(turn):.0f} deg in the hand"
        )
    return Verdict(True)


def _place(what: Judged, before: Snapshot, after: Snapshot) -> Verdict:
    holder = after.holder(what.obj)
    if holder:
        return Verdict(False, f"{what.obj} is still in the {holder} hand")
    if (what.obj, what.target) not in after.resting:
        on = sorted(surface for obj, surface in after.resting if obj == what.obj)
        return Verdict(False, f"{what.obj} does not rest on {what.target} (on: {', '.join(on) or 'nothing'})")
    tilt = _tilt(after.objects[what.obj][1])
    if tilt > TILT_RAD:
        return Verdict(False, f"{what.obj} stands tilted {np.rad2deg(tilt):.0f} deg")
    return Verdict(True)


def _pour(what: Judged, before: Snapshot, after: Snapshot) -> Verdict:
    had = before.granules_in_container
    gained = after.granules_in_target - before.granules_in_target
    if had == 0:
        return Verdict(False, f"{what.obj} held no granules at the start")
    if gained < POUR_FRACTION * had:
        return Verdict(False, f"{gained} of the {had} granules reached {what.target}")
    return Verdict(True)


def _pull(what: Judged, before: Snapshot, after: Snapshot) -> Verdict:
    if what.obj not in after.plugs_out:
        return Verdict(False, f"{what.obj} is still in its socket")
    return Verdict(True)


def _handover(what: Judged, before: Snapshot, after: Snapshot) -> Verdict:
    if (what.obj, what.hand) not in after.held:
        return Verdict(False, f"{what.obj} is not between the {what.hand} fingers")
    if (what.obj, what.giver) in after.held:
        return Verdict(False, f"the {what.giver} hand still holds {what.obj}")
    return Verdict(True)


_JUDGES = {
    "move": _move,
    "pick": _pick,
    "transport": _transport,
    "place": _place,
    "pour": _pour,
    "pull": _pull,
    "handover": _handover,
}
KINDS = tuple(_JUDGES)
"""The kinds of action :meth:`Truth.judge` judges."""


def _tilt(quat: np.ndarray) -> float:
    """The angle between an object's z axis and the world's vertical."""
    return float(np.arccos(np.clip(quat_rotate(quat, (0.0, 0.0, 1.0))[2], -1.0, 1.0)))


def _site_pose(sim: Sim, name: str) -> Pose7:
    site, quat = sim.model.site(name).id, np.empty(4)
    mujoco.mju_mat2Quat(quat, sim.data.site_xmat[site])
    return sim.data.site_xpos[site].copy(), quat
