"""Pour: a cup of granules on the right, and the payload unit (a box with a square opening) to fill.

As in the paper's first task: the robot picks up the container and pours its
granulate through the opening of the Smart Payload Unit. Sizes follow what
worked with OpenArm (docs/architecture.md §8): a 58 mm cup with 50 granules of 5 mm
radius; both objects within the right arm's reach. The seed places the
granules (a jittered, rotated lattice filled layer by layer from the bottom);
they settle within :data:`SETTLE_S`, before an episode's time 0.

What keeps 50 granules affordable (about 4x less solver work): their contacts
are frictionless (condim 1: they flow like a dry granulate that rolls freely),
they touch only scene objects, each other and the fingertips (contact bits),
and the CG solver stops at a tolerance of 1e-6.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from common.messages import Fact
from common.robot.description import RobotDescription
from services.twin.outcomes import PourOutcome, Region
from services.twin.scenes.base import (
    GRANULAR,
    TABLE,
    Part,
    Scene,
    SceneObject,
    add_object,
    compile_scene,
    new_spec,
    on_table,
)

__all__ = ["CUP", "GOAL", "GRANULE_RADIUS_M", "N_GRANULES", "SPU", "build"]

N_GRANULES = 50
GRANULE_RADIUS_M = 0.005
GRANULE_MASS_KG = 0.0008
_GRANULE_PRIORITY = 2
"""Above the robot's (1) and objects' (0): every granule contact takes the granule's condim and solref."""
GRANULE_SOLREF = (0.005, 1.0)
"""Stiffer than MuJoCo's default (0.02 s), so falling granules do not sink into thin walls."""
SOLVER_TOLERANCE = 1e-6
SETTLE_S = 0.5
"""Granules start in the air on a lattice; by then they lie still at the bottom of the cup."""
_GAP_M = 0.001
"""Clearance between granule start positions (and from the cup wall), so none starts in contact."""
_JITTER_M = 0.0003


@dataclass(frozen=True)
class Cup:
    """An open cylinder: a bottom disc and a ring of wall segments, origin at the bounding box centre."""

    outer_radius: float = 0.029
    height: float = 0.09
    wall: float = 0.003
    bottom: float = 0.004
    segments: int = 16

    @property
    def inner_radius(self) -> float:
        return self.outer_radius - self.wall

    def parts(self) -> tuple[Part, ...]:
        half_h = self.height / 2
        bottom = Part("cylinder", (self.outer_radius, self.bottom / 2), (0.0, 0.0, -half_h + self.bottom / 2))
        half_len = self.outer_radius * np.tan(np.pi / self.segments)
        wall_half = (self.height - self.bottom) / 2
        walls = []
        for k in range(self.segments):
            angle = 2 * np.pi * k / self.segments
            r = self.inner_radius + self.wall / 2
            walls.append(
                Part(
                    "box",
                    (self.wall / 2, float(half_len), wall_half),
                    (float(r * np.cos(angle)), float(r * np.sin(angle)), self.bottom / 2),
                    (float(np.cos(angle / 2)), 0.0, 0.0, float(np.sin(angle / 2))),
                )
            )
        return (bottom, *walls)

    def interior(self, body: str) -> Region:
        return Region(
            body,
            (0.0, 0.0, self.bottom / 2),
            (self.inner_radius,) * 2 + ((self.height - self.bottom) / 2,),
            True,
        )


@dataclass(frozen=True)
class PayloadUnit:
    """A closed box with a square opening in its lid (the paper's SPU); origin at its centre."""

    half: tuple[float, float, float] = (0.08, 0.08, 0.04)
    wall: float = 0.005
    base: float = 0.02
    """Thick enough that a granule falling from the cup cannot sink through it in one step."""
    opening_half: float = 0.045

    def parts(self) -> tuple[Part, ...]:
        hx, hy, hz = self.half
        t, o = self.wall / 2, self.opening_half
        rim_y, rim_x = (hy - o) / 2, (hx - o) / 2
        return (
            Part("box", (hx, hy, self.base / 2), (0.0, 0.0, -hz + self.base / 2)),
            Part("box", (t, hy, hz), (hx - t, 0.0, 0.0)),
            Part("box", (t, hy, hz), (-hx + t, 0.0, 0.0)),
            Part("box", (hx, t, hz), (0.0, hy - t, 0.0)),
            Part("box", (hx, t, hz), (0.0, -hy + t, 0.0)),
            Part("box", (hx, rim_y, t), (0.0, o + rim_y, hz - t)),
            Part("box", (hx, rim_y, t), (0.0, -o - rim_y, hz - t)),
            Part("box", (rim_x, o, t), (o + rim_x, 0.0, hz - t)),
            Part("box", (rim_x, o, t), (-o - rim_x, 0.0, hz - t)),
        )

    def cavity(self, body: str) -> Region:
        hx, hy, hz = self.half
        floor, ceiling = -hz + self.base, hz - self.wall
        return Region(
            body, (0.0, 0.0, (floor + ceiling) / 2), (hx - self.wall, hy - self.wall, (ceiling - floor) / 2)
        )


CUP = Cup()
SPU = PayloadUnit()
CONTAINER = SceneObject(
    name="container",
    parts=CUP.parts(),
    pos=on_table(0.30, -0.20, CUP.height / 2),
    mass=0.08,
    rgba=(0.2, 0.45, 0.8, 1.0),
)
TARGET = SceneObject(
    name="target",
    parts=SPU.parts(),
    pos=on_table(0.36, 0.0, SPU.half[2]),
    mass=2.0,
    surface=True,
    rgba=(0.85, 0.85, 0.8, 1.0),
)
GOAL = (Fact("poured", (CONTAINER.name, TARGET.name)),)
"""The task: the container's granules poured into the payload unit."""


def granule_positions(rng: np.random.Generator, n: int, cup: Cup = CUP) -> np.ndarray:
    """``n`` non-overlapping granule centres (n, 3) in the cup's frame, filled layer by layer."""
    spacing = 2 * GRANULE_RADIUS_M + _GAP_M
    reach = cup.inner_radius - GRANULE_RADIUS_M - _GAP_M / 2 - _JITTER_M
    z = -cup.height / 2 + cup.bottom + GRANULE_RADIUS_M + _GAP_M / 2
    points: list[np.ndarray] = []
    while len(points) < n:
        layer = _lattice_layer(rng, spacing, reach)
        points += [np.array([x, y, z]) for x, y in rng.permutation(layer)]
        z += spacing
    chosen = np.array(points[:n])
    chosen[:, :2] += rng.uniform(-_JITTER_M, _JITTER_M, (n, 2))
    return chosen


def _lattice_layer(rng: np.random.Generator, spacing: float, reach: float) -> np.ndarray:
    """A hexagonal lattice of ``spacing`` inside radius ``reach``, randomly rotated and shifted."""
    k = int(np.ceil(reach / spacing)) + 2
    i, j = np.meshgrid(np.arange(-k, k + 1), np.arange(-k, k + 1))
    grid = np.stack([(i + 0.5 * j) * spacing, j * spacing * np.sqrt(3) / 2], axis=-1).reshape(-1, 2)
    angle = rng.uniform(0, 2 * np.pi)
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    grid = grid @ rot.T + rng.uniform(-spacing / 2, spacing / 2, 2)
    return grid[np.hypot(grid[:, 0], grid[:, 1]) <= reach]


def _add_granules(spec: mujoco.MjSpec, centres: np.ndarray) -> tuple[str, ...]:
    names = []
    for i, centre in enumerate(centres):
        name = f"granule_{i:02d}"
        body = spec.worldbody.add_body(name=name, pos=centre.tolist())
        body.add_freejoint(name=f"{name}_free")
        geom = body.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=(GRANULE_RADIUS_M, 0.0, 0.0),
            mass=GRANULE_MASS_KG,
            rgba=(0.9, 0.75, 0.3, 1.0),
        )
        geom.contype = geom.conaffinity = GRANULAR
        geom.condim, geom.priority, geom.solref = 1, _GRANULE_PRIORITY, GRANULE_SOLREF
        names.append(name)
    return tuple(names)


def build(seed: int, robot: RobotDescription | None = None, *, n_granules: int = N_GRANULES) -> Scene:
    """The pour scene for ``seed``: granule start positions are the seed's only randomness."""
    rng = np.random.default_rng(seed)
    spec = new_spec("pour", solver=mujoco.mjtSolver.mjSOL_CG)
    spec.option.tolerance = SOLVER_TOLERANCE
    for obj in (CONTAINER, TARGET):
        add_object(spec, obj)
    granules = _add_granules(spec, granule_positions(rng, n_granules) + np.asarray(CONTAINER.pos))
    model = compile_scene(spec, robot, granular_fingers=True)
    outcome = PourOutcome(granules, target=SPU.cavity(TARGET.name), container=CUP.interior(CONTAINER.name))
    objects = {o.name: o for o in (TABLE, CONTAINER, TARGET)}
    return Scene("pour", seed, model, objects, outcome, GOAL, robot, granules=granules, settle_s=SETTLE_S)
