"""Coaster: a bottle to stand on a coaster, reachable by one arm, or (handover) only by the other.

As in the paper's second task. The bottle starts on the right (the right arm
grasps it); in ``coaster`` the coaster is also on the right, in
``coaster_handover`` it is far to the left, beyond the right arm's reach
(about 0.59 m from the shoulder, docs/architecture.md §8) but easy for the left arm,
so the bottle must change hands around x 0.3-0.4, y 0. The seed jitters both
start positions by up to :data:`JITTER_M`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from common.messages import Fact
from common.robot.description import RobotDescription
from services.twin.outcomes import CoasterOutcome
from services.twin.scenes.base import (
    TABLE,
    Part,
    Scene,
    SceneObject,
    add_object,
    compile_scene,
    new_spec,
    on_table,
)

__all__ = [
    "BOTTLE",
    "COASTER",
    "GOAL",
    "HANDOVER",
    "JITTER_M",
    "ONE_ARM",
    "CoasterLayout",
    "build",
    "build_handover",
]

JITTER_M = 0.005
BOTTLE_RADIUS_M, BOTTLE_HALF_HEIGHT_M = 0.028, 0.10
COASTER_RADIUS_M, COASTER_HALF_THICKNESS_M = 0.045, 0.003

BOTTLE = SceneObject(
    name="bottle",
    parts=(Part("cylinder", (BOTTLE_RADIUS_M, BOTTLE_HALF_HEIGHT_M)),),
    pos=on_table(0.0, 0.0, BOTTLE_HALF_HEIGHT_M),
    mass=0.3,
    rgba=(0.2, 0.6, 0.35, 1.0),
)
COASTER = SceneObject(
    name="coaster",
    parts=(Part("cylinder", (COASTER_RADIUS_M, COASTER_HALF_THICKNESS_M)),),
    pos=on_table(0.0, 0.0, COASTER_HALF_THICKNESS_M),
    mass=0.03,
    surface=True,
    rgba=(0.75, 0.3, 0.25, 1.0),
)
GOAL = (Fact("on", (BOTTLE.name, COASTER.name)),)
"""The task in either layout: the bottle standing on the coaster."""


@dataclass(frozen=True)
class CoasterLayout:
    """Where the bottle and the coaster start on the table (x, y in metres)."""

    name: str
    bottle_xy: tuple[float, float]
    coaster_xy: tuple[float, float]


ONE_ARM = CoasterLayout("coaster", bottle_xy=(0.30, -0.22), coaster_xy=(0.34, -0.05))
HANDOVER = CoasterLayout("coaster_handover", bottle_xy=(0.30, -0.22), coaster_xy=(0.32, 0.32))


def _placed(obj: SceneObject, xy: tuple[float, float], rng: np.random.Generator) -> SceneObject:
    x, y = np.asarray(xy) + rng.uniform(-JITTER_M, JITTER_M, 2)
    return replace(obj, pos=on_table(float(x), float(y), float(obj.half_extents()[2])))


def build(seed: int, robot: RobotDescription | None = None, *, layout: CoasterLayout = ONE_ARM) -> Scene:
    """The coaster scene for ``seed`` (jittered start positions) in ``layout``."""
    rng = np.random.default_rng(seed)
    bottle, coaster = _placed(BOTTLE, layout.bottle_xy, rng), _placed(COASTER, layout.coaster_xy, rng)
    spec = new_spec(layout.name)
    for obj in (bottle, coaster):
        add_object(spec, obj)
    model = compile_scene(spec, robot)
    objects = {o.name: o for o in (TABLE, bottle, coaster)}
    outcome = CoasterOutcome(bottle.name, coaster.name)
    return Scene(layout.name, seed, model, objects, outcome, GOAL, robot)


def build_handover(seed: int, robot: RobotDescription | None = None) -> Scene:
    """The handover variant: the coaster only the left arm reaches."""
    return build(seed, robot, layout=HANDOVER)
