"""Random tasks for the random executions: a scene, where its objects stand, and a goal the domain plans for.

After the seed's two heuristics for diversity (supplementary 1.1): random object placements, and
different combinations of actions. Each scene family draws its objects' positions within what the arms
reach (docs/architecture.md §8: x 0.2-0.45 m, |y| <= 0.4 m at table height; the pour template works from the
right) and one of a few goals, so the one planning domain produces its different plans:

- ``coaster``: the bottle on either side, the coaster on its side or across; ``on(bottle, coaster)``
  (with a handover when the coaster is beyond the picking arm, and optionally both arms home after),
  ``bound(bottle, <other hand>)`` (pick and handover) or ``bound(bottle, <its hand>)`` (a pick alone);
- ``pour``: cup and payload unit shifted; ``poured(container, target)``, optionally the arm home after;
- ``plug``: the socket (with its plug) moved; ``disconnected(plug)``, optionally the arm home after.

A placement is applied as :class:`MoveObject` shifts (from the scene's start, which its seed jitters by
a few mm) before planning; a draw the planner cannot
ground is drawn again (:data:`ATTEMPTS`), with the same generator, so a seed still gives one dataset.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from common.messages import Fact, MoveObject, SetNoise, Vec3
from services.twin.scenes.coaster import ONE_ARM
from services.twin.sim import Sim

__all__ = ["ATTEMPTS", "FAMILIES", "SETTLE_S", "Task", "demo_task", "draw_task", "staged"]

ATTEMPTS = 8
"""Draws of one episode's task before the collector gives up on it (each a placement the planner refused)."""
SETTLE_S = 0.1
"""Physics after the moves and before planning: moved objects come to rest in contact."""


class Task(NamedTuple):
    """One episode's setting: the twin's scene and seed, the moves before planning, the goal."""

    scene: str
    seed: int
    moves: tuple[MoveObject, ...]
    goal: tuple[Fact, ...]


def _shift(obj: str, dx: float, dy: float) -> MoveObject:
    return MoveObject(obj, delta=Vec3(float(dx), float(dy), 0.0))


def _home(*arms: str) -> tuple[Fact, ...]:
    return tuple(Fact("at_home", (arm,)) for arm in arms)


def _coaster(rng: np.random.Generator) -> tuple[tuple[MoveObject, ...], tuple[Fact, ...]]:
    """Bottle on a random side; the coaster on the same side (a direct place) or across (a handover),
    at least 15 cm from the bottle; one of four goals."""
    side = "left" if rng.random() < 0.3 else "right"
    sign = 1.0 if side == "left" else -1.0
    bottle = np.array([rng.uniform(0.26, 0.36), sign * rng.uniform(0.14, 0.28)])
    across = rng.random() < 0.4
    while True:
        y = -sign * rng.uniform(0.12, 0.32) if across else sign * rng.uniform(0.0, 0.10)
        coaster = np.array([rng.uniform(0.28, 0.40), y])
        if np.linalg.norm(coaster - bottle) >= 0.15:
            break
    moves = (
        _shift("coaster", *(coaster - np.asarray(ONE_ARM.coaster_xy))),
        _shift("bottle", *(bottle - np.asarray(ONE_ARM.bottle_xy))),
    )
    other = "right" if side == "left" else "left"
    choice = rng.choice(4, p=[0.5, 0.3, 0.1, 0.1])
    goal = {
        0: (Fact("on", ("bottle", "coaster")),),
        1: (Fact("on", ("bottle", "coaster")), *_home("left", "right")),
        2: (Fact("bound", ("bottle", other)),),
        3: (Fact("bound", ("bottle", side)),),
    }[int(choice)]
    return moves, goal


def _pour(rng: np.random.Generator) -> tuple[tuple[MoveObject, ...], tuple[Fact, ...]]:
    moves = (
        _shift("container", rng.uniform(-0.04, 0.04), rng.uniform(-0.05, 0.04)),
        _shift("target", rng.uniform(-0.03, 0.04), rng.uniform(-0.04, 0.06)),
    )
    goal = (Fact("poured", ("container", "target")),)
    return moves, goal + (_home("right") if rng.random() < 0.4 else ())


def _plug(rng: np.random.Generator) -> tuple[tuple[MoveObject, ...], tuple[Fact, ...]]:
    """The socket and its plug moved together (the weld holds their relative pose: no pull on it)."""
    dx, dy = rng.uniform(-0.03, 0.03), rng.uniform(-0.07, 0.07)
    moves = (_shift("socket", dx, dy), _shift("plug", dx, dy))
    goal = (Fact("disconnected", ("plug",)),)
    return moves, goal + (_home("right") if rng.random() < 0.4 else ())


FAMILIES: dict[str, Callable[[np.random.Generator], tuple[tuple[MoveObject, ...], tuple[Fact, ...]]]] = {
    "coaster": _coaster,
    "pour": _pour,
    "plug": _plug,
}
"""Scene name -> its draw of (moves before planning, goal)."""


def draw_task(rng: np.random.Generator, scenes: dict[str, float]) -> Task:
    """A scene drawn by weight, a scene seed, its placement and goal."""
    names = sorted(scenes)
    weights = np.array([scenes[n] for n in names], dtype=float)
    scene = names[int(rng.choice(len(names), p=weights / weights.sum()))]
    seed = int(rng.integers(0, 2**31 - 1))
    moves, goal = FAMILIES[scene](rng)
    return Task(scene, seed, moves, goal)


def demo_task(rng: np.random.Generator) -> Task:
    """A pick-and-place demonstration's task: bottle and coaster both before the right arm, apart."""
    bottle = np.array([rng.uniform(0.27, 0.35), rng.uniform(-0.28, -0.18)])
    coaster = np.array([rng.uniform(0.31, 0.39), rng.uniform(-0.10, -0.03)])
    moves = (
        _shift("coaster", *(coaster - np.asarray(ONE_ARM.coaster_xy))),
        _shift("bottle", *(bottle - np.asarray(ONE_ARM.bottle_xy))),
    )
    return Task("coaster", int(rng.integers(0, 2**31 - 1)), moves, (Fact("on", ("bottle", "coaster")),))


def staged(task: Task, sim: Sim | None = None, *, robot: str = "openarm", noise: bool = True) -> Sim:
    """A twin at ``task``'s start, to plan from: ``sim`` reset to its scene and seed (a new twin of
    ``robot`` when None), observation noise off unless ``noise``, the objects moved and left
    :data:`SETTLE_S` to come to rest (a stack's episode does the same over the bus)."""
    if sim is None:
        sim = Sim(task.scene, task.seed, robot=robot)
    else:
        sim.reset(task.scene, task.seed)
    if not noise:
        sim.inject(SetNoise())
    for move in task.moves:
        sim.inject(move)
    sim.step(round(SETTLE_S * 1e9 / sim.dt_ns))
    return sim
