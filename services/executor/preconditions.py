"""``between_steps``: checking an action against the observed state just before it starts.

This is how the prior work the RT paper compares with reacts: nothing is
watched while an action runs; before the next one starts, its preconditions and
what its first step assumes are compared with what is observed, and a mismatch
asks for a new plan. A precondition is checked only when the twin reports its
predicate at all (``on``, ``bound``, ``connected``: a fact absent from those is
false); purely symbolic ones (``free``, ``reachable``) are not observable and
are taken as planned. ``not estop`` is not checked either: the e-stop is the
robot's interlock, which holds the arms by itself until it is released, and a
plan asked for while it is pressed could not start any sooner (the planner
plans nothing under a pressed e-stop), so the action waits behind it.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import NamedTuple

import numpy as np

from common.messages import Action, ObservedState, Pose
from common.robot.transforms import compose, inverse, pose_to_arrays, quat_angle
from services.executor.expected import hand_of

__all__ = ["INTERLOCKS", "Tolerances", "mismatch"]

INTERLOCKS = frozenset({"estop"})
"""Predicates of safety interlocks: they hold the robot themselves, so no replan is asked for them."""


class Tolerances(NamedTuple):
    """How far an object may be from where the plan expects it (m, rad)."""

    position_m: float
    orientation_rad: float


def mismatch(
    action: Action,
    observed: ObservedState,
    reported: Collection[str],
    holders: Mapping[str, str],
    tolerances: Tolerances,
) -> str:
    """Why ``action`` should not start in ``observed``, or ``""`` when nothing observable disagrees.

    ``reported`` are the predicates the twin has reported so far; ``holders``
    maps each object bound so far to its hand.
    """
    return _preconditions(action, observed, reported) or _poses(action, observed, holders, tolerances)


def _preconditions(action: Action, observed: ObservedState, reported: Collection[str]) -> str:
    now = {(f.predicate, tuple(f.args)) for f in observed.facts if f.value}
    for fact in action.preconditions:
        if fact.predicate in INTERLOCKS:
            continue
        if fact.predicate in reported and ((fact.predicate, tuple(fact.args)) in now) != fact.value:
            return f"precondition {fact} of {action.id} ({action.name}) does not hold in the observed state"
    return ""


def _poses(
    action: Action, observed: ObservedState, holders: Mapping[str, str], tolerances: Tolerances
) -> str:
    step = action.steps[0]
    where = f"{action.id} ({action.name}) step {step.id}"
    for obj, expected in step.expected_objects.items():
        seen = observed.objects.get(obj)
        if seen is not None:
            why = _deviation(seen, expected, tolerances)
            if why:
                return f"{obj} is {why} from where {where} expects it"
    for obj, expected in step.expected_in_hand.items():
        hand = hand_of(obj, step, holders)
        seen, ee = observed.objects.get(obj), observed.end_effectors.get(hand)
        if seen is None or ee is None:
            continue
        why = _deviation(compose(inverse(ee), seen), expected, tolerances)
        if why:
            return f"{obj} is {why} in the {hand} hand from where {where} expects it"
    return ""


def _deviation(seen: Pose, expected: Pose, tolerances: Tolerances) -> str:
    (p, q), (pe, qe) = pose_to_arrays(seen), pose_to_arrays(expected)
    distance, angle = float(np.linalg.norm(p - pe)), quat_angle(q, qe)
    if distance > tolerances.position_m:
        return f"{distance * 1000:.0f} mm (tolerance {tolerances.position_m * 1000:.0f} mm)"
    if angle > tolerances.orientation_rad:
        return f"turned {angle:.2f} rad (tolerance {tolerances.orientation_rad:.2f} rad)"
    return ""
