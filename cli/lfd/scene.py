"""The planner's collision model as the check of a learned plan's free motions (:func:`plan_for`'s
``collides``): the robot at its observed joints and every object of the world at its observed pose.

It lives with the command line, not in the detector: the detector's learning needs no planner, and the
command that plans with it may use both services' code."""

from __future__ import annotations

import msgspec
import numpy as np

from common.messages import ObservedState, WorldDescription
from common.robot import Kinematics
from services.detector.lfd import Collides
from services.planner.scene_model import SceneModel

__all__ = ["GRAZE_M", "scene_check"]

GRAZE_M = 0.006
"""A contact shallower than this is a graze, not a hit. Over 30 new placements (seed 0) the open jaws'
outer finger touched the planner's model of the bottle in four: 4-6 mm deep in two (the twin completed
one, the bottle pushed aside still standing, and toppled the other), deeper in two (refused)."""


def scene_check(observed: ObservedState, world: WorldDescription, kinematics: Kinematics) -> Collides:
    """``collides(arm, samples)``: what the first of the arm's joint samples (T, 7), 10 ms apart, hits
    deeper than :data:`GRAZE_M` (and when), or ``""``."""
    objects = [msgspec.structs.replace(o, pose=observed.objects.get(o.name, o.pose)) for o in world.objects]
    scene = SceneModel(kinematics, msgspec.structs.replace(world, objects=objects))
    arm_joints = {j for arm in kinematics.description.arms.values() for j in arm.joints}
    named = zip(observed.joints.names, observed.joints.positions, strict=True)
    base = scene.q_full({n: p for n, p in named if n in arm_joints})
    model = kinematics.model

    def collides(arm: str, samples: np.ndarray) -> str:
        columns = [model.idx_qs[model.getJointId(j)] for j in kinematics.description.arm(arm).joints]
        start = 0
        while (hit := scene.first_collision(base, columns, samples[start:])) is not None:
            q = base.copy()
            q[columns] = samples[start + hit]
            contacts = [c for c in scene.collisions(q) if c.distance_m < -GRAZE_M]
            if contacts:
                return f"{'; '.join(map(str, contacts[:2]))} at {(start + hit) / 100:.2f} s"
            start += hit + 1
        return ""

    return collides
