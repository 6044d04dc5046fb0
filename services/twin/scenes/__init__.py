"""The twin's scenes by name, each built from its seed (and, optionally, the robot).

``build_scene("pour", seed, robot)`` compiles one; ``SCENES`` lists them;
``scene_goal("pour")`` is the task the scene asks for (its goal facts), the
one place the benchmarks and tests take a scene's goal from.
"""

from __future__ import annotations

from common.errors import ConfigError
from common.messages import Fact
from common.robot.description import RobotDescription
from services.twin.scenes import coaster, plug, pour
from services.twin.scenes.base import Scene, SceneBuilder, SceneObject

__all__ = ["SCENES", "Scene", "SceneBuilder", "SceneObject", "build_scene", "scene_goal"]

SCENES: dict[str, SceneBuilder] = {
    "pour": pour.build,
    "coaster": coaster.build,
    "coaster_handover": coaster.build_handover,
    "plug": plug.build,
}


def build_scene(name: str, seed: int, robot: RobotDescription | None) -> Scene:
    """Compile scene ``name`` for ``seed``; ``robot`` None builds the scene without a robot."""
    try:
        builder = SCENES[name]
    except KeyError:
        raise ConfigError(f"unknown scene {name!r}; known scenes: {', '.join(SCENES)}") from None
    return builder(seed, robot)


def scene_goal(name: str) -> tuple[Fact, ...]:
    """The goal facts of scene ``name``: what it asks for, whatever the seed.

    It builds the scene without a robot to read :attr:`Scene.goal` (a few ms),
    so the goal stays stated once, where the scene is defined.
    """
    return build_scene(name, 0, None).goal
