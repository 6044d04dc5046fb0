"""Geometric facts the symbols need, derived from the observed world before each solve.

``reachable(arm, thing)`` holds when the shared IK (:class:`~common.robot.Kinematics`,
the robot root at the world origin as in the twin) solves every grasp-site pose
that :file:`domain/reach.toml` lists for the thing (a grasp with its stand-off,
a place above a surface, a pour over a receptacle, a handover zone), each seeded
from the one before, as the arm would move through them. ``at_home(arm)`` holds
when the observed joints are at the robot's home pose. Nothing here knows a
scene: a coaster out of the right arm's reach simply yields no
``reachable(right, coaster)``, and the task planner finds a handover by itself.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Literal, NamedTuple

import msgspec
import numpy as np

from common.messages import Fact, JointState, ObjectDescription, Pose, Quat, Vec3, WorldDescription
from common.robot import Kinematics, RobotDescription
from services.planner.errors import DomainError

__all__ = [
    "DEFAULT_REACH_TABLE",
    "HOME_TOLERANCE_RAD",
    "Reach",
    "ReachEntry",
    "ReachTable",
    "Reachability",
    "at_home_facts",
    "half_height",
    "load_reach_table",
    "reachable_facts",
]

DEFAULT_REACH_TABLE = Path(__file__).parent / "domain" / "reach.toml"
HOME_TOLERANCE_RAD = 0.05
"""An arm whose every joint is this close to its home value counts as at home."""

Vec = tuple[float, float, float]


class ReachEntry(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Grasp-site offsets (m, world axes) from a thing's ``reference`` point that an arm must reach."""

    reference: Literal["centre", "top"]
    offsets: list[Vec]


class ReachTable(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The hand orientation, the zones in the air, and the reach entries by thing name or PDDL type."""

    orientation: tuple[float, float, float, float]
    zones: dict[str, Vec] = {}
    reach: dict[str, ReachEntry] = {}

    def entry(self, lineage: Sequence[str]) -> ReachEntry | None:
        """The first entry named in ``lineage`` (a thing's name, its type, that type's parents)."""
        return next((self.reach[key] for key in lineage if key in self.reach), None)


class Reach(NamedTuple):
    """Whether ``arm`` reaches every pose of ``thing``; ``miss_m`` is the worst IK position error (m)."""

    arm: str
    thing: str
    reachable: bool
    miss_m: float


def load_reach_table(path: Path = DEFAULT_REACH_TABLE) -> ReachTable:
    """Read a reach table; a missing file or a wrong field raises :class:`DomainError` naming it."""
    try:
        return msgspec.toml.decode(Path(path).read_bytes(), type=ReachTable)
    except (OSError, msgspec.DecodeError) as error:
        raise DomainError(f"cannot read reach table {path}: {error}") from None


def half_height(obj: ObjectDescription) -> float:
    """Half the vertical extent (m) of an upright object, from its MuJoCo-convention size."""
    match obj.shape:
        case "cylinder" | "capsule":
            return obj.size[1] + (obj.size[0] if obj.shape == "capsule" else 0.0)
        case "sphere":
            return obj.size[0]
        case _:
            return obj.size[2]


class Reachability:
    """Derives ``reachable(arm, thing)`` by IK for every arm of ``kinematics`` and every thing of a world."""

    def __init__(self, kinematics: Kinematics, table: ReachTable | None = None) -> None:
        self.kinematics = kinematics
        self.table = table or load_reach_table()
        self.arms = tuple(kinematics.description.arms)
        self._orientation = Quat(*self.table.orientation)

    def targets(
        self, world: WorldDescription, lineage: Mapping[str, Sequence[str]], poses: Mapping[str, Pose]
    ) -> dict[str, list[Pose]]:
        """Grasp-site poses to reach per thing: world objects with a reach entry, and every zone.

        ``lineage`` maps an object to the keys its entry is looked up by (see
        :meth:`ReachTable.entry`); ``poses`` overrides the world's poses with observed ones.
        """
        targets = {name: [self._pose(p)] for name, p in self.table.zones.items()}
        for obj in world.objects:
            entry = self.table.entry((obj.name, *lineage.get(obj.name, ())))
            if entry is not None:
                targets[obj.name] = self._offsets(obj, poses.get(obj.name, obj.pose), entry)
        return targets

    def assess(self, targets: Mapping[str, Sequence[Pose]]) -> list[Reach]:
        """One :class:`Reach` per arm and thing."""
        return [self._reach(arm, thing, poses) for thing, poses in targets.items() for arm in self.arms]

    def _reach(self, arm: str, thing: str, poses: Sequence[Pose]) -> Reach:
        seed, worst = None, 0.0
        for pose in poses:
            result = self.kinematics.solve_ik(arm, pose, seed)
            worst = max(worst, result.position_error_m)
            if not result.success:
                return Reach(arm, thing, False, worst)
            seed = result.q
        return Reach(arm, thing, True, worst)

    def _offsets(self, obj: ObjectDescription, pose: Pose, entry: ReachEntry) -> list[Pose]:
        p = pose.position
        lift = half_height(obj) if entry.reference == "top" else 0.0
        origin = np.array([p.x, p.y, p.z + lift])
        return [self._pose(origin + np.asarray(offset)) for offset in entry.offsets]

    def _pose(self, position: Iterable[float]) -> Pose:
        return Pose(position=Vec3(*(float(v) for v in position)), orientation=self._orientation)


def reachable_facts(reaches: Iterable[Reach]) -> list[Fact]:
    """``reachable(arm, thing)`` for every reach that succeeded."""
    return [Fact("reachable", (r.arm, r.thing)) for r in reaches if r.reachable]


def at_home_facts(joints: JointState, robot: RobotDescription, tol: float = HOME_TOLERANCE_RAD) -> list[Fact]:
    """``at_home(arm)`` for every arm whose observed joints are all within ``tol`` of ``robot.home_q``."""
    observed = dict(zip(joints.names, joints.positions, strict=True))
    facts = []
    for side, arm in robot.arms.items():
        if all(j in observed and abs(observed[j] - robot.home_q.get(j, 0.0)) <= tol for j in arm.joints):
            facts.append(Fact("at_home", (side,)))
    return facts
