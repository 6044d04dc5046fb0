"""Symbolic facts read off MuJoCo's contacts: ``bound``, ``on``, and who touches whom.

Every geom is labelled once with what it belongs to (a scene object, one
finger of one hand, or the rest of the robot); each observation then reduces
the active contacts to labelled pairs with numpy and reads the facts off them:

* ``bound(object, hand)``: the object touches both fingers of the hand;
* ``on(object, surface)``: the object rests on the surface (a contact whose
  normal is within 45° of vertical, the object above) and no hand holds it;
* touched objects (any robot geom on them), which clears a perception bias.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from common.messages import Fact
from services.twin.scenes.base import Scene

__all__ = ["ContactFacts", "Contacts"]

_VERTICAL = np.cos(np.deg2rad(45.0))
_UNLABELLED = -1


@dataclass(frozen=True)
class Contacts:
    """The labelled contacts of one instant, both ways round.

    ``touching`` holds ``(a, b)`` for every pair of labels in contact;
    ``resting`` holds ``(a, b)`` where ``a`` rests on top of ``b`` (the
    contact normal within 45° of vertical, ``a`` above).
    """

    touching: frozenset[tuple[int, int]]
    resting: frozenset[tuple[int, int]]


class ContactFacts:
    """Derives ``bound``/``on`` facts and touches for one compiled scene."""

    def __init__(self, scene: Scene) -> None:
        model = scene.model
        self.objects = scene.movable
        self.surfaces = scene.surfaces
        self.hands = tuple(scene.robot.arms) if scene.robot else ()
        names = list(dict.fromkeys((*self.objects, *self.surfaces)))
        self._label = {name: i for i, name in enumerate(names)}
        self._fingers = {
            hand: (len(names) + 2 * k, len(names) + 2 * k + 1) for k, hand in enumerate(self.hands)
        }
        self._robot = len(names) + 2 * len(self.hands)
        self._geom_label = self._label_geoms(model, scene)

    def _label_geoms(self, model: mujoco.MjModel, scene: Scene) -> np.ndarray:
        body_label = np.full(model.nbody, _UNLABELLED)
        if scene.robot is not None:
            arms = scene.robot.arms
            roots = {model.body_rootid[model.joint(a.joints[0]).bodyid[0]] for a in arms.values()}
            body_label[np.isin(model.body_rootid, list(roots))] = self._robot
            for hand, arm in arms.items():
                for finger, joint in zip(self._fingers[hand], arm.finger_joints, strict=True):
                    body_label[model.joint(joint).bodyid[0]] = finger
        for name, label in self._label.items():
            body_label[model.body(name).id] = label
        return body_label[model.geom_bodyid]

    def contacts(self, data: mujoco.MjData) -> Contacts:
        """The labelled contacts of ``data`` now (unlabelled geoms such as granules left out)."""
        ncon = data.ncon
        geoms = data.contact.geom[:ncon]
        labels = self._geom_label[geoms] if ncon else np.empty((0, 2), dtype=int)
        keep = (labels[:, 0] != _UNLABELLED) & (labels[:, 1] != _UNLABELLED) & (labels[:, 0] != labels[:, 1])
        labels, normal_z = labels[keep].tolist(), data.contact.frame[:ncon, 2][keep].tolist()
        touching = {(a, b) for a, b in labels} | {(b, a) for a, b in labels}
        resting = {(b, a) for (a, b), nz in zip(labels, normal_z, strict=True) if nz >= _VERTICAL}
        resting |= {(a, b) for (a, b), nz in zip(labels, normal_z, strict=True) if nz <= -_VERTICAL}
        return Contacts(frozenset(touching), frozenset(resting))

    def bound(self, contacts: Contacts) -> list[tuple[str, str]]:
        """``(object, hand)`` for every object touching both fingers of a hand."""
        held = []
        for hand, (f1, f2) in self._fingers.items():
            for obj in self.objects:
                label = self._label[obj]
                if (label, f1) in contacts.touching and (label, f2) in contacts.touching:
                    held.append((obj, hand))
        return held

    def on(self, contacts: Contacts, held: set[str]) -> list[tuple[str, str]]:
        """``(object, surface)`` for every free object resting on a surface."""
        resting = []
        for obj in self.objects:
            if obj in held:
                continue
            for surface in self.surfaces:
                if (self._label[obj], self._label[surface]) in contacts.resting:
                    resting.append((obj, surface))
        return resting

    def touched(self, contacts: Contacts) -> set[str]:
        """Objects some robot geom (a finger or a link) touches."""
        robot = {self._robot, *(f for pair in self._fingers.values() for f in pair)}
        labels = {a for a, b in contacts.touching if b in robot}
        return {obj for obj in self.objects if self._label[obj] in labels}

    def facts(self, data: mujoco.MjData) -> tuple[list[Fact], Contacts]:
        """``bound`` and ``on`` facts of ``data`` now, and the contacts they came from."""
        contacts = self.contacts(data)
        held = self.bound(contacts)
        facts = [Fact("bound", pair) for pair in held]
        facts += [Fact("on", pair) for pair in self.on(contacts, {obj for obj, _ in held})]
        return facts, contacts
