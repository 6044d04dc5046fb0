"""Failures injected into random executions: what the twin can do to make an action fail, and when.

With the collector's failure rate, an episode gets one fault, drawn among those its plan allows, at a
random instant of the step it fires in. Each fault aims at one execution (a labelled part of an action,
:mod:`services.detector.labels`); whether that execution (and any after it) really failed is decided
by the twin's ground truth afterwards, never assumed from the injection.

========================  =============  ====================================================================
kind                      aims at        what the twin does (:mod:`services.twin.injection`)
========================  =============  ====================================================================
``in_the_way``            move           the object to be picked slides 11-14 cm toward the hand while it
                                         comes to the stand-off (10 cm short of the grasp): the hand runs
                                         into it or is stopped short (a plug is grasped in its fixed
                                         socket: nothing slides into that hand's way)
``missed_grasp``          pick           the object (a plug: its socket, which carries it) slides 6-9 cm
                                         away, beyond the fingertips, while the hand reaches in
``drop``                  transport,     the held object is pushed 6-9 cm out along the hand's approach
                          handover       axis, past the fingertips, and falls (during the carry, or while
                                         the other hand comes to take it)
``slip``                  transport      the held object slides 6-8 cm down the jaws or pivots 25-40° about
                                         the jaw axis: still held, but not as the plan holds it
``target_moved``          place          the surface to put the object on slides 6-10 cm away during the
                                         carry or the lowering
``spill``                 pour           the receptacle slides 4-10 cm away during the roll: part or all
                                         of the granules miss it
``stuck``                 pull           the plug's release force is raised to 150-400 N as the pull starts
                                         (the gripper slips at about 65 N): it stays in
========================  =============  ====================================================================
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from typing import NamedTuple

import numpy as np

from common.errors import ConfigError
from common.messages import (
    Action,
    InjectionKind,
    MoveObject,
    ObjectInHandOffset,
    Pose,
    Quat,
    SetReleaseForce,
    Vec3,
)
from common.robot.transforms import quat_from_axis_angle
from services.detector.labels import label_map, step_name

__all__ = ["FAILURE_KINDS", "Aim", "Fault", "check_kinds", "draw_fault", "faults_for"]


class Fault(NamedTuple):
    """One injection: its kind, the execution it aims at (action index, label), the step it fires in and
    when (a fraction of that step's planned duration), and the injection itself."""

    kind: str
    action: int
    label: str
    step_id: str
    fraction: float
    injection: InjectionKind


_Drawn = tuple[float, InjectionKind]
"""When in its step a fault fires (a fraction of the step), and the injection."""


class Aim(NamedTuple):
    """A fault a plan allows: its kind, the execution it aims at (action index, label), its step."""

    kind: str
    action: int
    label: str
    step_id: str


def faults_for(actions: list[Action], movable: Collection[str]) -> list[Aim]:
    """Every (kind, execution, step) a fault could aim at in ``actions``, in plan order; ``movable`` are
    the scene's objects that can be moved (a place onto the fixed table cannot have its target moved)."""
    labels, aims = label_map(), []
    for index, action in enumerate(actions):
        steps = {step_name(action.id, s.id): s.id for s in action.steps}
        if action.name == "pick":
            aims.append(Aim("in_the_way", index, "move", steps["approach"]))
        if action.name in ("pick", "grasp"):
            aims.append(Aim("missed_grasp", index, "pick", steps["reach"]))
        for name, step_id in steps.items():
            if labels.label_of(action.name, name) == "transport":
                aims += [Aim("drop", index, "transport", step_id), Aim("slip", index, "transport", step_id)]
        if action.name == "place" and labels.roles.first("target", action.args) in movable:
            aims += [Aim("target_moved", index, "place", steps[s]) for s in ("carry", "lower")]
        if action.name == "pour":
            aims.append(Aim("spill", index, "pour", steps["roll"]))
        if action.name == "pull":
            aims.append(Aim("stuck", index, "pull", steps["pull"]))
        if action.name == "handover":
            aims.append(Aim("drop", index, "handover", steps["approach"]))
    return aims


def check_kinds(kinds: Collection[str]) -> None:
    """Refuse fault kinds that are none, or not all of :data:`FAILURE_KINDS`, naming them."""
    unknown = [kinds] if isinstance(kinds, str) else sorted(set(kinds) - set(FAILURE_KINDS))
    if unknown or not kinds:
        raise ConfigError(
            f"fault kinds must be a non-empty collection of {', '.join(FAILURE_KINDS)}; got {kinds!r}"
        )


def draw_fault(
    rng: np.random.Generator,
    actions: list[Action],
    movable: Collection[str],
    approach: Sequence[float],
    kinds: Collection[str] | None = None,
) -> Fault | None:
    """One fault of ``kinds`` (default: any) the plan allows, uniformly by aim, with its instant and size
    drawn; None if it allows none.

    ``approach`` is the hand's approach axis in the grasp-site frame (the planner's templates): a drop
    pushes the object along it, past the fingertips.
    """
    kinds = FAILURE_KINDS if kinds is None else kinds
    check_kinds(kinds)
    aims = [aim for aim in faults_for(actions, movable) if aim.kind in kinds]
    if not aims:
        return None
    aim = aims[int(rng.integers(len(aims)))]
    action = actions[aim.action]
    roles = label_map().roles
    obj, target = roles.first("object", action.args), roles.first("target", action.args)
    fraction, injection = _INJECTIONS[aim.kind](rng, obj, target, np.asarray(approach, dtype=float))
    return Fault(aim.kind, aim.action, aim.label, aim.step_id, fraction, injection)


def _horizontal(rng: np.random.Generator, size: tuple[float, float], angle_deg: tuple[float, float]) -> Vec3:
    """A horizontal shift of a drawn size (m), at a drawn angle from world +x (the hand's approach in a
    side grasp) to either side."""
    angle = np.deg2rad(rng.uniform(*angle_deg)) * rng.choice([-1.0, 1.0])
    length = rng.uniform(*size)
    return Vec3(float(length * np.cos(angle)), float(length * np.sin(angle)), 0.0)


def _slide(
    rng: np.random.Generator, obj: str, size: tuple[float, float], angle_deg: tuple[float, float]
) -> MoveObject:
    """``obj`` slides away horizontally (:func:`_horizontal`) over 0.2-0.5 s."""
    return MoveObject(obj, delta=_horizontal(rng, size, angle_deg), slide_s=float(rng.uniform(0.2, 0.5)))


def _in_the_way(rng: np.random.Generator, obj: str, target: str, approach: np.ndarray) -> _Drawn:
    """Toward the hand, past the stand-off, early enough in the approach that the hand meets it."""
    return float(rng.uniform(0.1, 0.5)), _slide(rng, obj, (0.11, 0.14), (150.0, 180.0))


def _missed_grasp(rng: np.random.Generator, obj: str, target: str, approach: np.ndarray) -> _Drawn:
    """Away from the hand, beyond its fingertips. A seated plug is welded to its socket: moving the socket
    carries it (pulling on it would not)."""
    moved = target if obj == "plug" else obj
    return float(rng.uniform(0.3, 0.8)), _slide(rng, moved, (0.06, 0.09), (0.0, 35.0))


def _drop(rng: np.random.Generator, obj: str, target: str, approach: np.ndarray) -> _Drawn:
    offset = Pose(Vec3(*(float(v) for v in approach * rng.uniform(0.06, 0.09))))
    return float(rng.uniform(0.2, 0.8)), ObjectInHandOffset(obj, offset)


def _slip(rng: np.random.Generator, obj: str, target: str, approach: np.ndarray) -> _Drawn:
    """Down the jaws (grasp-site -x, world down in a side grasp) or about the jaw axis (site y)."""
    if rng.random() < 0.5:
        offset = Pose(Vec3(-float(rng.uniform(0.06, 0.08)), 0.0, 0.0))
    else:
        angle = np.deg2rad(rng.uniform(25.0, 40.0)) * rng.choice([-1.0, 1.0])
        offset = Pose(orientation=Quat(*(float(v) for v in quat_from_axis_angle((0.0, 1.0, 0.0), angle))))
    return float(rng.uniform(0.2, 0.8)), ObjectInHandOffset(obj, offset)


def _target_moved(rng: np.random.Generator, obj: str, target: str, approach: np.ndarray) -> _Drawn:
    return float(rng.uniform(0.2, 0.9)), _slide(rng, target, (0.06, 0.10), (45.0, 135.0))


def _spill(rng: np.random.Generator, obj: str, target: str, approach: np.ndarray) -> _Drawn:
    return float(rng.uniform(0.0, 0.6)), _slide(rng, target, (0.04, 0.10), (45.0, 135.0))


def _stuck(rng: np.random.Generator, obj: str, target: str, approach: np.ndarray) -> _Drawn:
    return 0.0, SetReleaseForce(obj, float(rng.uniform(150.0, 400.0)))


_INJECTIONS = {  # in the order of the stored datasets' fault indices: append, never reorder
    "missed_grasp": _missed_grasp,
    "drop": _drop,
    "slip": _slip,
    "target_moved": _target_moved,
    "spill": _spill,
    "stuck": _stuck,
    "in_the_way": _in_the_way,
}
FAILURE_KINDS = tuple(_INJECTIONS)
"""The kinds of failure the collector injects, in the manifest's order."""
